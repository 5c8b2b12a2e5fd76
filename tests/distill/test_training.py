"""SmolLM2 in JAX against llama.cpp, LoRA training determinism and the GGUF adapter round trip.

Real weights from the embedded GGUF; training runs on a 3-block slice of them to stay short.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from tests.llm.conftest import TEST_THREADS, needs_llama

HAVE_TRAIN = all(importlib.util.find_spec(m) is not None for m in ("jax", "optax", "gguf"))
pytestmark = [needs_llama, pytest.mark.skipif(
    not HAVE_TRAIN, reason="the `train` extra (jax, optax, gguf) is not installed")]


@pytest.fixture(scope="module")
def weights():  # type: ignore[no-untyped-def]
    from llm_assist.distill.weights import load_gguf_weights
    from llm_assist.llm.llamacpp_models import embedded_model_path

    return load_gguf_weights(embedded_model_path())


@pytest.fixture(scope="module")
def client():  # type: ignore[no-untyped-def]
    from llm_assist.llm.llamacpp_client import LlamaCppClient

    c = LlamaCppClient(n_ctx=1024, n_threads=TEST_THREADS)
    yield c
    c.close()


def test_jax_model_predicts_what_llama_cpp_predicts(weights, client) -> None:  # type: ignore[no-untyped-def]
    import jax.numpy as jnp
    import llama_cpp

    from llm_assist.distill.model import block_params, forward_blocks, logits_at, rope_tables
    from llm_assist.llm.types import ChatMessage

    tokens = client.tokenize_chat([ChatMessage.user("What is the capital of France?")])
    spec = weights.spec
    cos, sin = rope_tables(spec, len(tokens))
    h, _ = forward_blocks(jnp.asarray(weights.embed[tokens]),
                          block_params(weights, 0, spec.n_layers), None, spec, cos, sin)
    ours = np.asarray(logits_at(h, jnp.asarray(weights.embed), jnp.asarray(weights.output_norm),
                                spec))
    from llm_assist.llm.llamacpp_models import embedded_model_path

    ref_model = llama_cpp.Llama(model_path=str(embedded_model_path()), n_ctx=256,
                                logits_all=True, n_threads=TEST_THREADS, verbose=False)
    ref_model.eval(tokens)
    ref = np.asarray(ref_model.scores[: len(tokens)])
    ref_model.close()
    # llama.cpp multiplies Q4_1 weights with 8-bit quantised activations; we use float32, so
    # logits differ by quantisation noise, and the next-token choices agree.
    assert (ours.argmax(-1) == ref.argmax(-1)).mean() >= 0.85
    # Here the first reply token is a near-tie (top logits within 0.1): llama.cpp's choice is
    # among our top three.
    assert ref[-1].argmax() in np.argsort(ours[-1])[-3:]
    assert np.corrcoef(ours[-1], ref[-1])[0, 1] > 0.99


def _small(weights, n_blocks: int = 3):  # type: ignore[no-untyped-def]
    spec = dataclasses.replace(weights.spec, n_layers=n_blocks)
    return dataclasses.replace(weights, spec=spec, blocks=weights.blocks[:n_blocks])


ROWS = [
    {"id": f"s{i}#0", "messages": [{"role": "system", "content": "You tune a planner."},
                                  {"role": "user", "content": f"Scene {i}: the left lane is free."}],
     "reply": '```python\nnew_args["lateral_offsets"] = [1.0, 2.0, 3.0]\n```\nReasoning: go left.'}
    for i in range(3)
]


def _train(weights, client, seed: int = 0):  # type: ignore[no-untyped-def]
    from llm_assist.distill.train import Tokenized, TrainConfig, tokenize_rows, train_lora
    from llm_assist.llm.types import ChatMessage

    def chat(msgs):  # type: ignore[no-untyped-def]
        return client.tokenize_chat([ChatMessage(m["role"], m["content"]) for m in msgs])

    tok = tokenize_rows(ROWS, chat, client.tokenize_reply)
    cfg = TrainConfig(rank=2, adapt_blocks=1, epochs=3, batch=2, lr=5e-3, warmup=1, seed=seed)
    val = Tokenized(tok.prefix, tok.rows[2:])
    return train_lora(_small(weights), Tokenized(tok.prefix, tok.rows[:2]), val, cfg,
                      log=lambda _: None), cfg


def test_lora_training_learns_and_is_deterministic(weights, client) -> None:  # type: ignore[no-untyped-def]
    first, cfg = _train(weights, client)
    again, _ = _train(weights, client)
    assert first.losses[-1] < first.losses[0]  # it learns the reply
    assert first.val_losses[-1] < first.val_losses[0]  # and it generalises to the held-out row
    assert set(first.loras) == {2} and set(first.loras[2]) == set(cfg.targets)
    for name, (a, b) in first.loras[2].items():
        a2, b2 = again.loras[2][name]
        assert np.array_equal(a, a2) and np.array_equal(b, b2), name
    other, _ = _train(weights, client, seed=1)
    assert not np.array_equal(other.loras[2]["attn_q"][0], first.loras[2]["attn_q"][0])


def test_adapter_round_trips_and_llama_cpp_applies_it(tmp_path: Path, weights) -> None:  # type: ignore[no-untyped-def]
    from llm_assist.distill.export import read_adapter, write_adapter
    from llm_assist.llm import LlamaCppClient, LLMConfigError, SamplingParams
    from llm_assist.llm.types import ChatMessage

    rng = np.random.default_rng(0)
    loras = {}
    for block in (28, 29):
        loras[block] = {}
        for name in ("attn_q", "ffn_down"):
            out_dim, in_dim = weights.blocks[block][name].shape
            loras[block][name] = (rng.normal(0, 0.5, (4, in_dim)).astype(np.float32),
                                  rng.normal(0, 0.5, (out_dim, 4)).astype(np.float32))
    path = write_adapter(tmp_path / "a.gguf", loras, alpha=8.0)
    back, alpha = read_adapter(path)
    assert alpha == 8.0 and set(back) == {28, 29}
    assert np.array_equal(back[29]["ffn_down"][1], loras[29]["ffn_down"][1])
    msgs = [ChatMessage.user("Say hello.")]
    params = SamplingParams(temperature=0.0, max_tokens=8)
    outs = []
    for adapter in (None, path):
        c = LlamaCppClient(n_ctx=512, n_threads=TEST_THREADS, adapter_path=adapter,
                           on_truncated="flag")
        outs.append(c.complete(msgs, params)[0].text)
        assert ("+a" in c.model_id) == (adapter is not None)
        c.close()
    assert outs[0] != outs[1]  # a strong random adapter changes the greedy reply
    with pytest.raises(LLMConfigError, match="adapter file not found"):
        LlamaCppClient(adapter_path=tmp_path / "missing.gguf")
    (tmp_path / "junk.gguf").write_bytes(b"GGUF" + b"\0" * 64)
    with pytest.raises(LLMConfigError):
        LlamaCppClient(n_threads=TEST_THREADS, adapter_path=tmp_path / "junk.gguf")


def test_validation_counts_a_reply_that_does_not_come_and_goes_on() -> None:
    """Validation runs after the training: a reply past its deadline is counted, not raised
    (on a loaded machine a raise lost a trained adapter's manifest)."""
    from llm_assist.distill.finetune import validate_replies

    logged: list[str] = []
    late = validate_replies(ROWS[:2], None, TEST_THREADS, timeout_s=1e-9, log=logged.append)
    assert late["failed"] == 2 and late["replies"] == [None, None] and late["parsed"] == 0
    assert len(logged) == 2 and "LLMTimeoutError" in logged[0]
    ok = validate_replies(ROWS[:1], None, TEST_THREADS, log=logged.append)
    assert ok["failed"] == 0 and isinstance(ok["replies"][0], str) and ok["parsed"] == 1.0


def test_block_weight_covers_exactly_the_python_block(client) -> None:  # type: ignore[no-untyped-def]
    from llm_assist.distill.train import TrainConfig, tokenize_rows
    from llm_assist.llm.types import ChatMessage

    block = '```python\nnew_args["lateral_offsets"] = [-1.0, -2.0, -3.0]\n```'
    rows = [{"id": f"g{i}#0", "messages": [{"role": "system", "content": "S"},
                                           {"role": "user", "content": u}], "reply": r}
            for i, (u, r) in enumerate((("a", block + "\nReasoning: the right lane is free."),
                                        ("b", "no block here.")))]
    tok = tokenize_rows(rows, lambda m: client.tokenize_chat(
        [ChatMessage(x["role"], x["content"]) for x in m]), client.tokenize_reply)
    first, second = tok.rows
    reply = first.rest[first.n_prompt:]
    assert bytes(client._llm.detokenize(list(reply[:first.n_block]))).decode() == block
    assert second.n_block == 0
    with pytest.raises(ValueError, match="block_weight"):
        TrainConfig(block_weight=0.5)
