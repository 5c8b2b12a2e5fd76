"""The container shared by scenario and history files: a zip of members with fixed timestamps.

Members are a JSON header and ``.npy`` arrays (plus, for histories, an embedded scenario file).
Writing is deterministic (fixed zip dates, no pickles), so equal content gives equal bytes.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Mapping
from pathlib import Path as FsPath

import numpy as np

from llm_assist.world.serialize import FieldError

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def npy_bytes(arr: np.ndarray) -> bytes:
    """One array in ``.npy`` format (never pickled)."""
    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=False)
    return buf.getvalue()


def pack(members: Mapping[str, bytes]) -> bytes:
    """A deflated zip of ``name -> bytes`` members in the given order, with fixed dates."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
        for name, data in members.items():
            info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, data)
    return buf.getvalue()


def read_array(zf: zipfile.ZipFile, name: str, dtype: type, ndim: int) -> np.ndarray:
    """Member ``<name>.npy`` with the expected dtype and rank; raises ``FieldError(name, ...)``."""
    try:
        raw = zf.read(f"{name}.npy")
    except KeyError:
        raise FieldError(name, "missing array") from None
    try:
        arr = np.lib.format.read_array(io.BytesIO(raw), allow_pickle=False)
    except (ValueError, EOFError) as exc:
        raise FieldError(name, f"unreadable array ({exc})") from None
    if arr.ndim != ndim:
        raise FieldError(name, f"expected {ndim} dimensions, got shape {arr.shape}")
    if arr.dtype != dtype:
        raise FieldError(name, f"expected dtype {np.dtype(dtype)}, got {arr.dtype}")
    return arr


def write_atomic(path: FsPath, data: bytes) -> FsPath:
    """Write a file through a temporary sibling, so a partial file never replaces a good one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path
