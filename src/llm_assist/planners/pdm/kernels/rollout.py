"""Feeds :func:`~llm_assist.planners.pdm.kernels.leads.rollout_idm` from a proposal generator.

The generator keeps its numpy state (time-major ``(T + 1, N)`` arrays) and its shapely corridor
tests; this module packs the candidates of every lead-search step and the forecast into flat
tables and lets the kernel run the steps. Scenes the kernel does not cover (red-light polygons
with holes or several parts, single-vertex paths) return False and the caller runs numpy.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.planners.pdm import kernels
from llm_assist.planners.pdm.kernels.leads import rollout_idm
from llm_assist.planners.pdm.paths import MIN_PROGRESS_M

if TYPE_CHECKING:
    from llm_assist.planners.pdm.observation import Forecast
    from llm_assist.planners.pdm.proposals import ProposalGenerator

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

__all__ = ["extend_compiled", "rollout_compiled"]

_TABLES: weakref.WeakKeyDictionary[Forecast, tuple[FloatArray, FloatArray, IntArray] | None] = (
    weakref.WeakKeyDictionary())


def _forecast_tables(fc: Forecast) -> tuple[FloatArray, FloatArray, IntArray] | None:
    """Object table ``(K, 11)``, red-light rings and their starts (None: unsupported shapes)."""
    if fc in _TABLES:
        return _TABLES[fc]
    out: tuple[FloatArray, FloatArray, IntArray] | None
    polys = list(fc.red_light_polygons)
    if any(not isinstance(p, shapely.Polygon) or len(p.interiors) or p.is_empty for p in polys):
        out = None
    else:
        objects = np.empty((fc.num_boxes, 11))  # BOX_COLUMNS
        objects[:, 0:2] = fc.centers
        objects[:, 2:4] = fc.dxy
        for col, values in enumerate((fc.cos_h, fc.sin_h, fc.half_lengths, fc.half_widths,
                                      fc.radii), 4):
            objects[:, col] = values
        objects[:, 9] = np.where(fc.is_agent, fc.speeds, 0.0)
        objects[:, 10] = fc.headings
        if polys:
            rings = [np.asarray(p.exterior.coords, np.float64)[:, :2] for p in polys]
            starts = np.concatenate([[0], np.cumsum([len(r) for r in rings])]).astype(np.intp)
            coords = np.ascontiguousarray(np.concatenate(rings))
        else:
            starts, coords = np.zeros(1, np.intp), np.zeros((0, 2))
        out = objects, coords, starts
    _TABLES[fc] = out
    return out


def _consts(gen: ProposalGenerator, square: float) -> tuple[FloatArray, FloatArray]:
    veh = gen.vehicle
    idm = np.array([gen.sampling.dt_s, gen.idm_cfg.acceleration_exponent,
                    float(not gen.quirks.idm_unclamped_desired_gap),
                    float(not gen.quirks.idm_allow_reverse), square])
    geom = np.array([veh.rear_axle_to_center_m, veh.half_length_m, veh.half_width_m,
                     np.hypot(veh.half_length_m, veh.half_width_m)])
    return idm, geom


def rollout_compiled(gen: ProposalGenerator) -> bool:
    """Run the proposal horizon of ``gen`` in the kernel (False: not supported, nothing done)."""
    tables = _forecast_tables(gen.forecast)
    paths = gen.proposals.paths
    if tables is None or any(len(p) < 2 for p in paths):
        return False
    objects, rings, starts = tables
    t_end = gen.sampling.proposal_num_poses
    rate = gen.idm_cfg.leading_agent_update_rate
    first = not gen.quirks.first_step_lead_zero
    slot = np.full(gen._x.shape[0], -1, np.intp)
    times = [t for t in range(1, t_end + 1) if t % rate == 0 or (t == 1 and first)]
    slot[times] = np.arange(len(times))
    box, red, prog = gen._leads.tables(range(len(paths)), times)
    table, row_table = gen._bundle_tables
    idm_c, geom = _consts(gen, 0.0)  # numpy's vector step squares by a product
    lat = np.ascontiguousarray(gen._lat, np.intp)
    idm = np.ascontiguousarray(np.stack([gen.target_velocities, gen._s0, gen._headway,
                                         gen._accel, gen._decel]))
    rollout_idm(gen._x, gen._v, gen._lx, gen._lv, gen._lr, 1, t_end, slot,
                gen._leads.sample_times, lat, gen._group_starts(lat),
                idm, idm_c, box, red, prog, gen._path_len.astype(np.float64),
                table, row_table, objects, rings, starts, geom,
                bool(gen.quirks.lead_buffer_leak), kernels.DEDUPLICATE and len(lat) > 1)
    return True


def extend_compiled(gen: ProposalGenerator, index: int) -> bool:
    """Continue proposal ``index`` to the output horizon in the kernel (``extend``)."""
    tables = _forecast_tables(gen.forecast)
    p = int(gen._lat[index])
    path = gen.proposals.paths[p]
    if tables is None or len(path) < 2:
        return False
    objects, rings, starts = tables
    t0 = gen.sampling.proposal_num_poses
    t_end = gen.sampling.trajectory_num_poses
    rate = gen.idm_cfg.leading_agent_update_rate
    slot = np.full(t_end + 1, -1, np.intp)
    times = [t for t in range(t0 + 1, t_end + 1) if t % rate == 0]
    slot[times] = np.arange(len(times))
    box, red, prog = gen._leads.tables((p,), times)
    x, v, lx, lv, lr = (np.ascontiguousarray(a[: t_end + 1, index: index + 1])
                        for a in (gen._x, gen._v, gen._lx, gen._lv, gen._lr))
    idm_c, geom = _consts(gen, 2.0)  # the scalar reference step squares with pow
    idm = np.array([[a[index]] for a in (gen.target_velocities, gen._s0, gen._headway,
                                         gen._accel, gen._decel)], np.float64)
    zero = np.zeros(1, np.intp)
    rollout_idm(x, v, lx, lv, lr, t0 + 1, t_end, slot, gen._leads.sample_times,
                zero, zero, idm, idm_c, box, red, prog, np.array([path.length]),
                gen._path_table(p), np.array([[MIN_PROGRESS_M], [path.length], [0.0]]),
                objects, rings, starts, geom, False, False)
    for arr, col in zip((gen._x, gen._v, gen._lx, gen._lv, gen._lr), (x, v, lx, lv, lr),
                        strict=True):
        arr[: t_end + 1, index] = col[:, 0]
    return True
