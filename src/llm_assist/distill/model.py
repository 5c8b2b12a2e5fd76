"""SmolLM2 (llama architecture) forward pass in JAX, with LoRA on the block matrices.

Written against llama.cpp's conventions (:mod:`weights`) so that greedy replies of this model
and of llama.cpp agree: RMSNorm, "normal" rotary embedding on adjacent pairs, grouped-query
causal attention, SwiGLU feed-forward, tied output head. LoRA adds ``scale * B (A x)`` to each
adapted matrix ``W x`` (``A``: (rank, in), ``B``: (out, rank), ``scale = alpha / rank``), the
same rule llama.cpp applies to a GGUF LoRA adapter.

Segments can start after cached keys and values (``past``), so a prompt shared by many rows
(the system prompt) is computed once and each row runs only its own tokens.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from llm_assist.distill.weights import LlamaSpec, LlamaWeights

__all__ = ["Params", "block_params", "forward_blocks", "logits_at", "rope_tables"]

Params = dict[str, Any]
"""A pytree of arrays: ``{"blocks": [per-block dict], ...}``."""


def _jnp() -> Any:
    import jax.numpy as jnp  # the ``train`` extra

    return jnp


def rope_tables(spec: LlamaSpec, length: int, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin tables, each (length, head_dim / 2), for positions start..start+length-1."""
    half = spec.head_dim // 2
    inv = spec.rope_base ** (-np.arange(half, dtype=np.float64) * 2.0 / spec.head_dim)
    ang = np.arange(start, start + length, dtype=np.float64)[:, None] * inv[None, :]
    return np.cos(ang).astype(np.float32), np.sin(ang).astype(np.float32)


def block_params(weights: LlamaWeights, start: int, stop: int) -> list[dict[str, Any]]:
    """The base weights of blocks ``start..stop-1`` as JAX arrays."""
    jnp = _jnp()
    return [{k: jnp.asarray(v) for k, v in weights.blocks[i].items()} for i in range(start, stop)]


def _rms(x: Any, w: Any, eps: float) -> Any:
    jnp = _jnp()
    return x * (1.0 / jnp.sqrt(jnp.mean(x * x, axis=-1, keepdims=True) + eps)) * w


def _rope(x: Any, cos: Any, sin: Any) -> Any:
    """Rotate adjacent pairs of ``x`` (T, H, D) by the tables (T, D/2)."""
    jnp = _jnp()
    t, h, d = x.shape
    pairs = x.reshape(t, h, d // 2, 2)
    a, b = pairs[..., 0], pairs[..., 1]
    c, s = cos[:, None, :], sin[:, None, :]
    return jnp.stack([a * c - b * s, a * s + b * c], axis=-1).reshape(t, h, d)


def _linear(x: Any, block: dict[str, Any], lora: dict[str, Any] | None, name: str,
            scale: float) -> Any:
    y = x @ block[name].T
    if lora is not None and name in lora:
        a, b = lora[name]
        y = y + scale * ((x @ a.T) @ b.T)
    return y


def _block(h: Any, block: dict[str, Any], lora: dict[str, Any] | None, spec: LlamaSpec,
           cos: Any, sin: Any, past: tuple[Any, Any] | None, scale: float
           ) -> tuple[Any, tuple[Any, Any]]:
    """One block on ``h`` (T, d_model) at positions P..P+T-1 after ``past`` keys and values
    ((P, n_kv, hd) each, already rotated); returns the new states and this segment's K/V."""
    jnp = _jnp()
    import jax

    t = h.shape[0]
    hd, nh, nkv = spec.head_dim, spec.n_heads, spec.n_kv_heads
    x = _rms(h, block["attn_norm"], spec.rms_eps)
    q = _rope(_linear(x, block, lora, "attn_q", scale).reshape(t, nh, hd), cos, sin)
    k = _rope(_linear(x, block, lora, "attn_k", scale).reshape(t, nkv, hd), cos, sin)
    v = _linear(x, block, lora, "attn_v", scale).reshape(t, nkv, hd)
    kk, vv = (k, v) if past is None else (jnp.concatenate([past[0], k]),
                                          jnp.concatenate([past[1], v]))
    n_past = kk.shape[0] - t
    mask = (jnp.arange(kk.shape[0])[None, :] <= jnp.arange(t)[:, None] + n_past)[None, None]
    rep = nh // nkv
    att = jnp.einsum("qgrd,kgd->grqk", q.reshape(t, nkv, rep, hd), kk) / np.sqrt(hd)
    att = jax.nn.softmax(jnp.where(mask, att, -1e30), axis=-1)
    o = jnp.einsum("grqk,kgd->qgrd", att, vv).reshape(t, nh * hd)
    h = h + _linear(o, block, lora, "attn_output", scale)
    x = _rms(h, block["ffn_norm"], spec.rms_eps)
    g = jax.nn.silu(_linear(x, block, lora, "ffn_gate", scale))
    out = h + _linear(g * _linear(x, block, lora, "ffn_up", scale), block, lora, "ffn_down",
                      scale)
    return out, (k, v)


def forward_blocks(h: Any, blocks: list[dict[str, Any]], loras: list[dict[str, Any]] | None,
                   spec: LlamaSpec, cos: Any, sin: Any, scale: float = 1.0,
                   past: list[tuple[Any, Any]] | None = None
                   ) -> tuple[Any, list[tuple[Any, Any]]]:
    """Hidden states (T, d_model) after ``blocks`` (with their LoRA, if any), causal, after
    each block's ``past`` K/V (None: position 0); also returns each block's segment K/V.
    ``cos``/``sin`` are the rotary tables of this segment's positions."""
    kvs = []
    for i, block in enumerate(blocks):
        h, kv = _block(h, block, None if loras is None else loras[i], spec, cos, sin,
                       None if past is None else past[i], scale)
        kvs.append(kv)
    return h, kvs


def logits_at(h: Any, weights_out: Any, norm: Any, spec: LlamaSpec) -> Any:
    """Logits (N, vocab) of hidden states (N, d_model) through the final norm and head."""
    return _rms(h, norm, spec.rms_eps) @ weights_out.T
