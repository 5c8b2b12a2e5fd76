"""Overlap of oriented boxes: the separating-axis test, and the pairs of objects whose boxes
overlap at some sample."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.core.geometry import box_corners
from llm_assist.core.indices import AgentIndex

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def box_overlaps(
    states_a: FloatArray, states_b: FloatArray, inflate_m: float = 0.0
) -> BoolArray:
    """Separating-axis overlap test of oriented boxes, broadcast over leading axes.

    Args:
        states_a: ``(..., 7)`` box states (``AgentIndex``).
        states_b: ``(..., 7)`` box states, broadcastable against ``states_a``.
        inflate_m: Grow every box by this margin on each side.
    """
    ca = _corners(states_a, inflate_m)
    cb = _corners(states_b, inflate_m)
    ca, cb = np.broadcast_arrays(ca, cb)
    sep = np.zeros(ca.shape[:-2], bool)
    for poly in (ca, cb):
        for k in range(2):
            edge = poly[..., k + 1, :] - poly[..., k, :]
            axis = np.stack([-edge[..., 1], edge[..., 0]], -1)
            pa = np.einsum("...kd,...d->...k", ca, axis)
            pb = np.einsum("...kd,...d->...k", cb, axis)
            sep |= (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~sep


def _corners(states: FloatArray, inflate_m: float) -> FloatArray:
    """Box corners of ``(..., 7)`` object states, each half-size grown by ``inflate_m``."""
    hl = states[..., AgentIndex.LENGTH] / 2 + inflate_m
    hw = states[..., AgentIndex.WIDTH] / 2 + inflate_m
    return box_corners(states[..., :3], 2.0 * hl, 2.0 * hw)


def colliding_pairs(
    states: FloatArray, valid: BoolArray, inflate_m: float = 0.0
) -> list[tuple[int, int, int]]:
    """Pairs of objects whose boxes overlap at some sample: ``(first sample, i, j)``, i < j.

    Args:
        states: ``(T, N, 7)`` box states.
        valid: ``(T, N)``.
        inflate_m: Safety margin added to every box.
    """
    n = valid.shape[1]
    if n < 2:
        return []
    iu, ju = np.triu_indices(n, 1)
    radius = 0.5 * np.hypot(states[..., AgentIndex.LENGTH], states[..., AgentIndex.WIDTH])
    dx = states[:, iu, 0] - states[:, ju, 0]
    dy = states[:, iu, 1] - states[:, ju, 1]
    near = (np.hypot(dx, dy) < radius[:, iu] + radius[:, ju] + 2 * inflate_m) & valid[:, iu] & valid[:, ju]
    tt, pp = np.nonzero(near)
    if not len(tt):
        return []
    hit = box_overlaps(states[tt, iu[pp]], states[tt, ju[pp]], inflate_m)
    found: dict[tuple[int, int], int] = {}
    for t, p in zip(tt[hit].tolist(), pp[hit].tolist(), strict=True):
        key = (int(iu[p]), int(ju[p]))
        if key not in found:
            found[key] = t
    return sorted((t, i, j) for (i, j), t in found.items())
