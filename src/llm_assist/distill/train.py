"""LoRA fine-tuning of the embedded model on a distillation dataset, on CPU with JAX.

Rows are tokenised exactly as the llama.cpp client prompts the model (its chat template and
tokenizer); the loss is the reply's tokens only (the python block, the rationale and the
end-of-turn token). Two savings make a 30-block model trainable on two cores:

* only the last ``adapt_blocks`` blocks carry LoRA, so the frozen blocks' outputs are computed
  once per row before training;
* every row shares the system prompt, so each step runs it once through the adapted blocks and
  each row runs only its own tokens after it (cached keys and values).

Deterministic for a seed: the row order, the split, the initialisation and XLA's CPU kernels.
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from llm_assist.distill.model import block_params, forward_blocks, logits_at, rope_tables
from llm_assist.distill.weights import LINEAR_NAMES, LlamaWeights

__all__ = [
    "Tokenized",
    "TokenizedRow",
    "TrainConfig",
    "TrainResult",
    "config_dict",
    "predict_next",
    "split_rows",
    "tokenize_rows",
    "train_lora",
]

_log = logging.getLogger(__name__)
_BLOCK_OPEN = "```python"
_BUCKET = 32  # rows are padded to a multiple of this many tokens (fewer recompilations)


@dataclass(frozen=True, slots=True)
class TrainConfig:
    """Hyper-parameters (all recorded in the adapter's manifest).

    Attributes:
        rank: LoRA rank.
        alpha: LoRA alpha (scale ``alpha / rank``).
        adapt_blocks: How many of the last blocks carry LoRA.
        targets: Which block matrices (GGUF names) carry LoRA.
        epochs: Passes over the training rows.
        batch: Rows per step.
        lr: Adam learning rate (linear warm-up over ``warmup`` steps, then constant).
        warmup: Warm-up steps.
        seed: Row order, split and initialisation.
        val_fraction: Share of scenarios held out for validation (split by scenario).
        max_rows_per_scenario: Rows kept per labelled scenario (its first triggers).
        drop_ties: Leave out the rows of scenarios where every menu item scored the same and
            below 1 (nothing helped, so the label is ``keep`` by the tie rule, not by merit).
        mirror: Add the mirror image of every training row (left and right exchanged,
            :mod:`~llm_assist.distill.mirror`); validation rows stay as labelled.
        block_weight: Loss weight of the reply's python block tokens against the rationale's
            (1: every token alike). The decision is one or two tokens of the block (which key,
            the sign of the first offset) among ~35 reply tokens, so with equal weights a
            model that never reads the free side still reaches a low mean loss.
    """

    rank: int = 8
    alpha: float = 16.0
    adapt_blocks: int = 4
    targets: tuple[str, ...] = LINEAR_NAMES
    epochs: int = 4
    batch: int = 4
    lr: float = 1e-3
    warmup: int = 10
    seed: int = 0
    val_fraction: float = 0.15
    max_rows_per_scenario: int = 3
    drop_ties: bool = False
    mirror: bool = False
    block_weight: float = 1.0

    def __post_init__(self) -> None:
        if not 1 <= self.rank <= 64 or not self.alpha > 0:
            raise ValueError("need 1 <= rank <= 64 and alpha > 0")
        if not 1 <= self.adapt_blocks <= 64 or not set(self.targets) <= set(LINEAR_NAMES):
            raise ValueError(f"adapt_blocks in [1, 64]; targets among {LINEAR_NAMES}")
        if not (1 <= self.epochs <= 100 and 1 <= self.batch <= 64 and 0 < self.lr < 1):
            raise ValueError("need 1 <= epochs <= 100, 1 <= batch <= 64, 0 < lr < 1")
        if not 0.0 <= self.val_fraction < 1.0 or self.max_rows_per_scenario < 1:
            raise ValueError("need 0 <= val_fraction < 1 and max_rows_per_scenario >= 1")
        if not 1.0 <= self.block_weight <= 100.0:
            raise ValueError("need 1 <= block_weight <= 100")


@dataclass(frozen=True, slots=True)
class TokenizedRow:
    """One row's tokens after the shared system prefix.

    Attributes:
        id: Row id.
        group: Scenario key (the split unit).
        rest: Tokens after the shared prefix: the user turn, the assistant header, the reply.
        n_prompt: How many of ``rest`` are prompt (the reply starts there).
        reply: The target reply text.
        n_block: How many of the reply's tokens are its python block (0: no block).
    """

    id: str
    group: str
    rest: tuple[int, ...]
    n_prompt: int
    reply: str
    n_block: int = 0


@dataclass(frozen=True)
class Tokenized:
    """Rows sharing one system prefix."""

    prefix: tuple[int, ...]
    rows: tuple[TokenizedRow, ...]


@dataclass
class TrainResult:
    """What training produced: LoRA pairs per absolute block index, and its record."""

    loras: dict[int, dict[str, tuple[np.ndarray, np.ndarray]]]
    losses: list[float] = field(default_factory=list)
    val_losses: list[float] = field(default_factory=list)
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    steps: int = 0


def _common_prefix(seqs: Sequence[Sequence[int]]) -> int:
    n = min(len(s) for s in seqs)
    first = seqs[0]
    for i in range(n):
        if any(s[i] != first[i] for s in seqs):
            return i
    return n


def tokenize_rows(rows: Sequence[dict[str, Any]], chat: Callable[[list[dict[str, str]]], list[int]],
                  reply: Callable[[str], list[int]]) -> Tokenized:
    """Tokenise rows with the client's chat template (``chat``) and reply tokenizer.

    Raises:
        ValueError: Rows do not share a system prompt (train one prompt format at a time).
    """
    if not rows:
        raise ValueError("no rows to tokenise")
    prompts = [chat(r["messages"]) for r in rows]
    systems = {r["messages"][0]["content"] for r in rows}
    if len(systems) != 1:
        raise ValueError(f"rows use {len(systems)} different system prompts; need one")
    # The shared part ends before the user turn; keep one token back so every row's first own
    # token is predicted from a real context.
    n = max(1, _common_prefix(prompts) - 1) if len(prompts) > 1 else len(prompts[0]) // 2
    out = []
    n_end = len(reply(""))  # what the reply tokenizer appends (the end-of-turn token)
    for r, p in zip(rows, prompts, strict=True):
        text = r["reply"]
        target = reply(text)
        # The PAR reply opens with its block (menu.MenuItem.block): up to the closing fence.
        end = text.find("```", len(_BLOCK_OPEN)) if text.startswith(_BLOCK_OPEN) else -1
        n_block = 0 if end < 0 else min(len(target), len(reply(text[:end + 3])) - n_end)
        out.append(TokenizedRow(str(r["id"]), str(r["id"]).split("#")[0],
                                tuple(p[n:]) + tuple(target), len(p) - n, r["reply"],
                                n_block))
    return Tokenized(tuple(prompts[0][:n]), tuple(out))


def split_rows(rows: Sequence[dict[str, Any]], val_fraction: float, seed: int,
               max_per_group: int) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Deduplicate by id, keep ``max_per_group`` rows per scenario, split by scenario hash."""
    seen: set[str] = set()
    per: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        rid = str(r["id"])
        if rid in seen:
            continue
        seen.add(rid)
        per.setdefault(rid.split("#")[0], []).append(r)
    train: list[dict[str, Any]] = []
    val: list[dict[str, Any]] = []
    for group in sorted(per):
        h = int(hashlib.sha256(f"{seed}:{group}".encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
        (val if h < val_fraction else train).extend(per[group][:max_per_group])
    return train, val


def _pad(n: int) -> int:
    return -(-n // _BUCKET) * _BUCKET


def train_lora(weights: LlamaWeights, train: Tokenized, val: Tokenized | None,
               config: TrainConfig, log: Callable[[str], None] = _log.info) -> TrainResult:
    """Train LoRA on the last ``config.adapt_blocks`` blocks; returns the pairs and losses."""
    import jax
    import jax.numpy as jnp
    import optax

    t0, c0 = time.perf_counter(), time.process_time()
    spec = weights.spec
    first = spec.n_layers - config.adapt_blocks
    if first < 0:
        raise ValueError(f"adapt_blocks {config.adapt_blocks} > {spec.n_layers} blocks")
    frozen = block_params(weights, 0, first)
    adapted = block_params(weights, first, spec.n_layers)
    embed = jnp.asarray(weights.embed)
    head = embed if weights.output is None else jnp.asarray(weights.output)
    norm = jnp.asarray(weights.output_norm)
    prefix = np.asarray(train.prefix)
    n_pre = len(prefix)

    # -- frozen blocks, once: the shared prefix, then every row after it ----------------------
    # Weights go in as arguments, never as closed-over constants: XLA would constant-fold
    # transposes of every matrix at each compilation (minutes per bucket).
    cos_p, sin_p = rope_tables(spec, n_pre)

    @jax.jit
    def frozen_prefix(blocks: Any, emb: Any, toks: Any) -> Any:
        return forward_blocks(emb[toks], blocks, None, spec, cos_p, sin_p)

    h_pre, kv_pre = frozen_prefix(frozen, embed, jnp.asarray(prefix))

    @jax.jit
    def frozen_rest(blocks: Any, emb: Any, past: Any, tokens: Any) -> Any:
        cos, sin = rope_tables(spec, tokens.shape[0], n_pre)
        return forward_blocks(emb[tokens], blocks, None, spec, cos, sin, past=past)[0]

    all_rows = train.rows + (val.rows if val is not None else ())
    length = _pad(max(len(r.rest) for r in all_rows))  # one shape: one compilation

    def prepare(tok: Tokenized) -> list[dict[str, Any]]:
        items = []
        for row in tok.rows:
            if tok.prefix != train.prefix:
                raise ValueError("validation rows need the training rows' system prefix")
            toks = np.zeros(length, dtype=np.int32)
            toks[: len(row.rest)] = row.rest
            # Position p predicts token p + 1: the reply's tokens are the targets.
            pos = np.arange(row.n_prompt - 1, len(row.rest) - 1, dtype=np.int32)
            h = frozen_rest(frozen, embed, kv_pre, jnp.asarray(toks))
            tgt = np.asarray(row.rest[row.n_prompt:], dtype=np.int32)
            w = np.ones(len(tgt), dtype=np.float32)
            w[: row.n_block] = config.block_weight
            items.append({"h": np.asarray(h), "pos": pos, "tgt": tgt, "w": w, "len": length})
        return items

    log(f"frozen blocks 0-{first - 1}: {len(train.rows)} training rows")
    items = prepare(train)
    val_items = prepare(val) if val is not None and val.rows else []
    log(f"frozen pass done in {time.perf_counter() - t0:.0f} s")

    # -- LoRA parameters -------------------------------------------------------------------
    rng = np.random.default_rng(config.seed)
    loras: list[dict[str, Any]] = []
    for b in range(config.adapt_blocks):
        pair = {}
        for name in config.targets:
            out_dim, in_dim = weights.blocks[first + b][name].shape
            a = rng.normal(0.0, 1.0 / np.sqrt(in_dim), size=(config.rank, in_dim))
            pair[name] = (jnp.asarray(a, dtype=jnp.float32),
                          jnp.zeros((out_dim, config.rank), dtype=jnp.float32))
        loras.append(pair)
    scale = config.alpha / config.rank
    h_pre_j = jnp.asarray(h_pre)

    fixed = {"adapted": adapted, "head": head, "norm": norm, "h_pre": h_pre_j}

    def loss_fn(params: list[dict[str, Any]], fx: dict[str, Any], h: Any, pos: Any, tgt: Any,
                w: Any) -> Any:
        _, kv_s = forward_blocks(fx["h_pre"], fx["adapted"], params, spec, cos_p, sin_p, scale)
        cos, sin = rope_tables(spec, h.shape[1], n_pre)

        def one(hr: Any, p: Any, t: Any, wr: Any) -> Any:
            out, _ = forward_blocks(hr, fx["adapted"], params, spec, cos, sin, scale,
                                    past=kv_s)
            logits = logits_at(out[p], fx["head"], fx["norm"], spec)
            ce = optax.softmax_cross_entropy_with_integer_labels(logits, t)
            return jnp.sum(ce * wr), jnp.sum(wr)

        tot, cnt = jax.vmap(one)(h, pos, tgt, w)
        return jnp.sum(tot) / jnp.maximum(jnp.sum(cnt), 1.0)

    schedule = optax.linear_schedule(0.0, config.lr, max(1, config.warmup))
    opt = optax.adam(schedule)
    state = opt.init(loras)

    @jax.jit
    def step(params: Any, st: Any, fx: Any, h: Any, pos: Any, tgt: Any, w: Any) -> Any:
        loss, grads = jax.value_and_grad(loss_fn)(params, fx, h, pos, tgt, w)
        updates, st = opt.update(grads, st, params)
        return optax.apply_updates(params, updates), st, loss

    eval_loss = jax.jit(loss_fn)

    # One shape for every batch: one compilation of the step (each new shape costs minutes).
    n_t = -(-max(len(it["tgt"]) for it in items + val_items) // 16) * 16

    def batch_arrays(batch: list[dict[str, Any]]) -> tuple[Any, ...]:
        h = np.zeros((config.batch, length, spec.d_model), dtype=np.float32)
        pos = np.zeros((config.batch, n_t), dtype=np.int32)
        tgt = np.zeros((config.batch, n_t), dtype=np.int32)
        w = np.zeros((config.batch, n_t), dtype=np.float32)  # short batches: zero-weight rows
        for i, it in enumerate(batch):
            h[i, : it["len"]] = it["h"]
            k = len(it["tgt"])
            pos[i, :k], tgt[i, :k], w[i, :k] = it["pos"], it["tgt"], it["w"]
        return jnp.asarray(h), jnp.asarray(pos), jnp.asarray(tgt), jnp.asarray(w)

    def mean_val() -> float:
        if not val_items:
            return float("nan")
        losses = [float(eval_loss(loras, fixed, *batch_arrays(val_items[i:i + config.batch])))
                  for i in range(0, len(val_items), config.batch)]
        return float(np.mean(losses))

    result = TrainResult({})
    result.val_losses.append(mean_val())
    order_rng = np.random.default_rng(config.seed + 1)
    for epoch in range(config.epochs):
        order = order_rng.permutation(len(items))
        for i in range(0, len(order), config.batch):
            batch = [items[j] for j in order[i:i + config.batch]]
            loras, state, loss = step(loras, state, fixed, *batch_arrays(batch))
            result.losses.append(float(loss))
            result.steps += 1
        result.val_losses.append(mean_val())
        log(f"epoch {epoch + 1}/{config.epochs}: train loss "
            f"{np.mean(result.losses[-max(1, len(order) // config.batch):]):.4f}, "
            f"val loss {result.val_losses[-1]:.4f} ({time.perf_counter() - t0:.0f} s)")
    result.loras = {first + b: {n: (np.asarray(a), np.asarray(bm)) for n, (a, bm) in p.items()}
                    for b, p in enumerate(loras)}
    result.seconds = time.perf_counter() - t0
    result.cpu_seconds = time.process_time() - c0
    return result


def config_dict(config: TrainConfig) -> dict[str, Any]:
    """The config as JSON data."""
    d = asdict(config)
    d["targets"] = list(config.targets)
    return d


def predict_next(weights: LlamaWeights, loras: dict[int, dict[str, tuple[np.ndarray, np.ndarray]]],
                 config: TrainConfig, sequences: Sequence[Sequence[int]]) -> list[np.ndarray]:
    """The model's argmax next token at every position of each sequence (with the LoRA).

    Greedy decoding produces a sequence exactly when the argmax after each of its prefixes is
    its next token, so this checks another decoder's greedy reply in one forward pass.
    """
    import jax
    import jax.numpy as jnp

    spec = weights.spec
    blocks = block_params(weights, 0, spec.n_layers)
    lora_list = [{n: (jnp.asarray(a), jnp.asarray(b)) for n, (a, b) in loras.get(i, {}).items()}
                 for i in range(spec.n_layers)]
    length = _pad(max(len(s) for s in sequences))
    cos, sin = rope_tables(spec, length)
    scale = config.alpha / config.rank
    embed = jnp.asarray(weights.embed)
    head = embed if weights.output is None else jnp.asarray(weights.output)

    @jax.jit
    def run(blks: Any, lrs: Any, emb: Any, hd: Any, norm: Any, toks: Any) -> Any:
        h, _ = forward_blocks(emb[toks], blks, lrs, spec, cos, sin, scale)
        return jnp.argmax(logits_at(h, hd, norm, spec), axis=-1)

    out = []
    for seq in sequences:
        toks = np.zeros(length, dtype=np.int32)
        toks[: len(seq)] = seq
        pred = run(blocks, lora_list, embed, head, jnp.asarray(weights.output_norm),
                   jnp.asarray(toks))
        out.append(np.asarray(pred)[: len(seq)])
    return out
