"""LoRA adapters as GGUF files that llama.cpp applies at run time (``lora_path``).

Tensor names follow llama.cpp's adapter loader: ``blk.{i}.{matrix}.weight.lora_a`` with numpy
shape (rank, in) and ``...lora_b`` with shape (out, rank); ``adapter.lora.alpha`` makes
llama.cpp scale the product by ``alpha / rank``, the same scale training used.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = ["read_adapter", "write_adapter"]


def write_adapter(path: str | Path, loras: Mapping[int, Mapping[str, tuple[np.ndarray, np.ndarray]]],
                  alpha: float, dtype: str = "f32") -> Path:
    """Write ``{block: {matrix: (A, B)}}`` as a GGUF LoRA adapter for a llama model.

    Args:
        path: Output file.
        loras: Per block index, per GGUF matrix name, the (A, B) pair.
        alpha: LoRA alpha (the scale is ``alpha / rank``).
        dtype: ``"f32"`` or ``"f16"`` storage.
    """
    import gguf  # the ``train`` extra

    if dtype not in ("f32", "f16"):
        raise ValueError("dtype must be f32 or f16")
    np_dtype = np.float32 if dtype == "f32" else np.float16
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    writer = gguf.GGUFWriter(str(tmp), "llama")
    writer.add_string("general.type", "adapter")
    writer.add_string("adapter.type", "lora")
    writer.add_float32("adapter.lora.alpha", float(alpha))
    for block in sorted(loras):
        for name in sorted(loras[block]):
            a, b = loras[block][name]
            base = f"blk.{block}.{name}.weight"
            writer.add_tensor(base + ".lora_a", np.ascontiguousarray(a, dtype=np_dtype))
            writer.add_tensor(base + ".lora_b", np.ascontiguousarray(b, dtype=np_dtype))
    writer.write_header_to_file()
    writer.write_kv_data_to_file()
    writer.write_tensors_to_file()
    writer.close()
    tmp.replace(path)
    return path


def read_adapter(path: str | Path) -> tuple[dict[int, dict[str, tuple[np.ndarray, np.ndarray]]],
                                              float]:
    """The ``{block: {matrix: (A, B)}}`` pairs (float32) and alpha of an adapter file.

    Raises:
        ValueError: Not a LoRA adapter, or a pair is incomplete.
    """
    import gguf

    reader = gguf.GGUFReader(str(path))
    kind = reader.fields.get("adapter.type")
    alpha = reader.fields.get("adapter.lora.alpha")
    if kind is None or kind.contents() != "lora" or alpha is None:
        raise ValueError(f"{path}: not a GGUF LoRA adapter")
    parts: dict[tuple[int, str], dict[str, np.ndarray]] = {}
    for t in reader.tensors:
        stem, _, which = t.name.rpartition(".")
        fields = stem.split(".")
        if which not in ("lora_a", "lora_b") or len(fields) != 4 or fields[0] != "blk":
            raise ValueError(f"{path}: unexpected tensor {t.name}")
        data = np.asarray(gguf.quants.dequantize(t.data, t.tensor_type), dtype=np.float32)
        parts.setdefault((int(fields[1]), fields[2]), {})[which] = data
    out: dict[int, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for (block, name), ab in parts.items():
        if set(ab) != {"lora_a", "lora_b"}:
            raise ValueError(f"{path}: blk.{block}.{name} lacks lora_a or lora_b")
        out.setdefault(block, {})[name] = (ab["lora_a"], ab["lora_b"])
    return out, float(alpha.contents())
