"""Llama-architecture weights read from a GGUF file into float32 numpy arrays (``gguf`` package).

The tensors keep GGUF's layout and llama.cpp's conventions, so a model computed from them agrees
with llama.cpp and a LoRA adapter trained on them loads into llama.cpp unchanged: matrices are
``(out, in)`` row-major (``y = x @ W.T``); the query and key rows are already permuted for
llama.cpp's "normal" rotary embedding, which rotates adjacent pairs ``(2i, 2i + 1)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from llm_assist.core.digest import file_sha256

__all__ = ["LINEAR_NAMES", "LlamaSpec", "LlamaWeights", "load_gguf_weights"]

LINEAR_NAMES: tuple[str, ...] = ("attn_q", "attn_k", "attn_v", "attn_output", "ffn_gate",
                                 "ffn_up", "ffn_down")
"""The per-block matrices (GGUF names), the ones LoRA may adapt."""


@dataclass(frozen=True, slots=True)
class LlamaSpec:
    """Shape hyper-parameters of a llama-architecture model (from the GGUF metadata)."""

    n_layers: int
    d_model: int
    d_ff: int
    n_heads: int
    n_kv_heads: int
    vocab: int
    rope_base: float
    rms_eps: float

    @property
    def head_dim(self) -> int:
        """Width of one attention head."""
        return self.d_model // self.n_heads


@dataclass(frozen=True)
class LlamaWeights:
    """All weights, float32.

    Attributes:
        spec: Shapes.
        embed: (vocab, d_model) token embeddings (also the output head when tied).
        output: (vocab, d_model) output head, or None when tied to ``embed``.
        output_norm: (d_model,) final RMSNorm weight.
        blocks: Per block: ``attn_norm``, ``ffn_norm`` (d_model,) and :data:`LINEAR_NAMES`
            matrices (out, in).
        sha256: Hash of the GGUF file they came from.
    """

    spec: LlamaSpec
    embed: np.ndarray
    output: np.ndarray | None
    output_norm: np.ndarray
    blocks: tuple[dict[str, np.ndarray], ...]
    sha256: str


def _field(reader: Any, key: str) -> Any:
    f = reader.fields.get(key)
    if f is None:
        raise ValueError(f"GGUF metadata lacks {key}")
    return f.contents()


def load_gguf_weights(path: str | Path) -> LlamaWeights:
    """Dequantise every tensor of a llama GGUF file.

    Raises:
        ValueError: Not a llama-architecture model, or a tensor is missing.
    """
    import gguf  # the ``train`` extra

    reader = gguf.GGUFReader(str(path))
    arch = _field(reader, "general.architecture")
    if arch != "llama":
        raise ValueError(f"{path}: architecture {arch!r}, need 'llama'")
    p = "llama."
    tensors = {t.name: t for t in reader.tensors}

    def get(name: str) -> np.ndarray:
        t = tensors.get(name)
        if t is None:
            raise ValueError(f"{path}: tensor {name} missing")
        return np.ascontiguousarray(gguf.quants.dequantize(t.data, t.tensor_type),
                                    dtype=np.float32)

    embed = get("token_embd.weight")
    spec = LlamaSpec(
        n_layers=int(_field(reader, p + "block_count")),
        d_model=int(_field(reader, p + "embedding_length")),
        d_ff=int(_field(reader, p + "feed_forward_length")),
        n_heads=int(_field(reader, p + "attention.head_count")),
        n_kv_heads=int(_field(reader, p + "attention.head_count_kv")),
        vocab=int(embed.shape[0]),
        rope_base=float(_field(reader, p + "rope.freq_base")),
        rms_eps=float(_field(reader, p + "attention.layer_norm_rms_epsilon")),
    )
    blocks = tuple(
        {"attn_norm": get(f"blk.{i}.attn_norm.weight"), "ffn_norm": get(f"blk.{i}.ffn_norm.weight"),
         **{n: get(f"blk.{i}.{n}.weight") for n in LINEAR_NAMES}}
        for i in range(spec.n_layers))
    output = get("output.weight") if "output.weight" in tensors else None
    return LlamaWeights(spec, embed, output, get("output_norm.weight"), blocks,
                        file_sha256(path))
