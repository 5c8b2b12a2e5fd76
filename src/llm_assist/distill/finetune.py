"""The whole teaching run: dataset rows -> LoRA -> GGUF adapter -> llama.cpp check -> manifest.

:func:`finetune` is what ``llm-assist llm finetune`` runs. Besides the adapter it writes a
manifest (data hash, seeds, hyper-parameters, base-model hash, timings, validation scores) and
the loss curve as PNG. Validation runs the adapter *in llama.cpp*, the way the planner will:
greedy replies to the held-out prompts, with and without the PAR grammar, scored by parse rate,
non-empty blocks and label agreement; and the same greedy replies checked against the trained JAX model,
to check that llama.cpp with the adapter reproduces the trained model (its greedy reply is the
JAX model's argmax at every reply token, :func:`~llm_assist.distill.train.predict_next`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from llm_assist.core.digest import file_sha256
from llm_assist.core.jsonio import write_json
from llm_assist.distill.dataset import TRAIN_SEED_LIMIT, DatasetError, load_rows, without_ties
from llm_assist.distill.export import write_adapter
from llm_assist.distill.mirror import mirrored_rows
from llm_assist.distill.train import (
    Tokenized,
    TrainConfig,
    TrainResult,
    config_dict,
    predict_next,
    split_rows,
    tokenize_rows,
    train_lora,
)

__all__ = ["FinetuneReport", "finetune", "training_rows", "validate_replies"]


@dataclass(frozen=True)
class FinetuneReport:
    """Where the outputs went and the headline numbers."""

    adapter: Path
    manifest: Path
    loss_png: Path | None
    manifest_data: dict[str, Any]


def _messages(row: dict[str, Any]) -> list[Any]:
    from llm_assist.llm.types import ChatMessage

    return [ChatMessage(m["role"], m["content"]) for m in row["messages"]]


def validate_replies(rows: Sequence[dict[str, Any]], adapter: Path | None,
                     n_threads: int | None = None, grammar: bool = True,
                     timeout_s: float = 600.0, log: Callable[[str], None] = print
                     ) -> dict[str, Any]:
    """Greedy llama.cpp replies (with the adapter) to ``rows``' prompts, scored against labels.

    Returns:
        ``rows``, ``parsed`` (share that parse), ``non_empty`` (share with a parameter set),
        ``label_match`` (share whose parameters equal the label's), ``failed`` (replies that
        did not come within ``timeout_s`` or failed in the backend), ``replies`` (None where
        failed), ``latency_s``.
    """
    from llm_assist.llm.errors import LLMError
    from llm_assist.llm.llamacpp_client import LlamaCppClient
    from llm_assist.llm.types import SamplingParams
    from llm_assist.planners.assist.reply_grammars import par_paper_grammar
    from llm_assist.planners.assist.reply_par import parse_par_reply
    from llm_assist.planners.assist.reply_types import ParReply

    client = LlamaCppClient(n_ctx=2048, n_threads=n_threads, adapter_path=adapter,
                            on_truncated="flag")
    constraint = par_paper_grammar(60, include_brake=False) if grammar else None
    replies: list[str | None] = []
    parsed, non_empty, match, failed, lat = 0, 0, 0, 0, []
    # Validation comes after the training: a slow or failing reply is counted, never raised,
    # so a loaded machine cannot lose the trained adapter's manifest.
    params = SamplingParams(temperature=0.0, max_tokens=96, timeout_s=timeout_s)
    try:
        for row in rows:
            t0 = time.perf_counter()
            try:
                (c,) = client.complete(_messages(row), params, constraint)
            except LLMError as exc:
                failed += 1
                replies.append(None)
                log(f"validation: no reply ({type(exc).__name__}: {exc})")
                continue
            lat.append(time.perf_counter() - t0)
            replies.append(c.text)
            got = parse_par_reply(c.text)
            want = parse_par_reply(row["reply"])
            if isinstance(got, ParReply):
                parsed += 1
                non_empty += bool(got.values)
                match += isinstance(want, ParReply) and dict(got.values) == dict(want.values)
    finally:
        client.close()
    n = max(1, len(rows))
    return {"rows": len(rows), "parsed": parsed / n, "non_empty": non_empty / n,
            "label_match": match / n, "failed": failed,
            "latency_s_median": float(np.median(lat)) if lat else None,
            "replies": replies}


def training_rows(data: Path, config: TrainConfig, log: Callable[[str], None] = print
                  ) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Dataset ``data``'s rows as used (ties dropped if configured), and the training rows
    (mirror images added if configured) and validation rows of ``config``'s split.

    Raises:
        DatasetError: The dataset is missing, malformed, empty or holds evaluation seeds.
    """
    rows = load_rows(data)
    leaked = sorted({r["provenance"]["seed"] for r in rows
                     if r.get("provenance", {}).get("seed", 0) >= TRAIN_SEED_LIMIT})
    if leaked:
        raise DatasetError(f"{data}: rows from evaluation seeds {leaked[:5]}; train on seeds "
                           f"< {TRAIN_SEED_LIMIT} only")
    if config.drop_ties:
        kept = without_ties(rows)
        log(f"drop_ties: {len(rows) - len(kept)} rows of scenarios where every menu item "
            "tied below 1 left out")
        rows = kept
    train_rows, val_rows = split_rows(rows, config.val_fraction, config.seed,
                                      config.max_rows_per_scenario)
    if not train_rows:
        raise DatasetError(f"{data}: no training rows")
    log(f"{len(rows)} rows -> {len(train_rows)} training, {len(val_rows)} validation")
    if config.mirror:
        # Mirrors of training rows only: a validation scenario's image would leak its label.
        mirrors = mirrored_rows(train_rows)
        log(f"mirror: {len(mirrors)} mirrored training rows added")
        train_rows = [*train_rows, *mirrors]
    return rows, train_rows, val_rows


def finetune(data: str | Path, out: str | Path, config: TrainConfig = TrainConfig(),
             n_threads: int | None = None, check_jax: int = 4,
             log: Callable[[str], None] = print) -> FinetuneReport:
    """Train, export and validate an adapter from dataset ``data`` into ``out`` (a .gguf).

    Raises:
        DatasetError: The dataset is missing, malformed, empty or holds evaluation seeds.
    """
    from llm_assist.distill.weights import load_gguf_weights
    from llm_assist.llm.llamacpp_client import LlamaCppClient
    from llm_assist.llm.llamacpp_models import embedded_model_path

    data, out = Path(data), Path(out)
    rows, train_rows, val_rows = training_rows(data, config, log)
    base = embedded_model_path()
    client = LlamaCppClient(n_ctx=2048, n_threads=n_threads)
    try:
        def chat(msgs: list[dict[str, str]]) -> list[int]:
            return client.tokenize_chat(_messages({"messages": msgs}))

        tok = tokenize_rows([*train_rows, *val_rows], chat, client.tokenize_reply)
        val_ids = {str(r["id"]) for r in val_rows}
        train_tok = Tokenized(tok.prefix, tuple(r for r in tok.rows if r.id not in val_ids))
        val_tok = Tokenized(tok.prefix, tuple(r for r in tok.rows if r.id in val_ids))
        weights = load_gguf_weights(base)
        result = train_lora(weights, train_tok, val_tok, config, log)
        write_adapter(out, result.loras, config.alpha)
    finally:
        client.close()
    jax_agree = None
    if check_jax and val_rows:
        # llama.cpp's greedy replies (adapter, no grammar) against the trained JAX model.
        probe = val_rows[:check_jax]
        got = validate_replies(probe, out, n_threads, grammar=False, log=log)["replies"]
        probe, replies = ([r for r, t in zip(probe, got, strict=True) if t is not None],
                          [t for t in got if t is not None])
        client = LlamaCppClient(n_ctx=2048, n_threads=n_threads)
        try:
            seqs, starts = [], []
            for row, text in zip(probe, replies, strict=True):
                prompt = client.tokenize_chat(_messages(row))
                starts.append(len(prompt))
                seqs.append(prompt + client.tokenize_reply(text))
        finally:
            client.close()
        preds = predict_next(weights, result.loras, config, seqs)
        same = sum(bool(np.array_equal(p[s - 1:len(q) - 1], np.asarray(q[s:])))
                   for p, q, s in zip(preds, seqs, starts, strict=True))
        jax_agree = same / len(probe) if probe else None
    log("validating with llama.cpp")
    val_check = validate_replies(val_rows, out, n_threads, log=log) if val_rows else {}
    base_check = validate_replies(val_rows, None, n_threads, log=log) if val_rows else {}
    loss_png = _plot(result, out.with_suffix(".loss.png"))
    manifest = {
        "adapter": out.name, "adapter_sha256": file_sha256(out),
        "base_model": base.name, "base_model_sha256": weights.sha256,
        "data": data.name, "data_sha256": file_sha256(data),
        "rows": {"total": len(rows), "train": len(train_tok.rows), "val": len(val_tok.rows)},
        "seeds": sorted({int(r["provenance"]["seed"]) for r in rows}),
        "types": sorted({str(r["provenance"]["scenario_type"]) for r in rows}),
        "config": config_dict(config),
        "train": {"steps": result.steps, "seconds": round(result.seconds, 1),
                  "cpu_seconds": round(result.cpu_seconds, 1),
                  "final_loss": result.losses[-1] if result.losses else None,
                  "val_losses": result.val_losses},
        "validation": {"taught": {k: v for k, v in val_check.items() if k != "replies"},
                       "base": {k: v for k, v in base_check.items() if k != "replies"},
                       "jax_llamacpp_greedy_agreement": jax_agree},
    }
    man_path = out.with_suffix(".manifest.json")
    write_json(man_path, manifest, indent=1)
    return FinetuneReport(out, man_path, loss_png, manifest)


def _plot(result: TrainResult, path: Path) -> Path | None:
    if not result.losses:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=100)
    ax.plot(np.arange(1, len(result.losses) + 1), result.losses, lw=1, label="train (per step)")
    if result.val_losses:
        per_epoch = max(1, result.steps // max(1, len(result.val_losses) - 1))
        xs = np.arange(len(result.val_losses)) * per_epoch
        ax.plot(xs, result.val_losses, "o-", label="validation")
    ax.set_xlabel("step")
    ax.set_ylabel("reply cross-entropy [nats/token]")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
