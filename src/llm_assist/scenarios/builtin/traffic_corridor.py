"""Vehicle paths packed into arrays (pose and desired-speed lookups for all vehicles at once) and
the search of each vehicle's corridor ahead for the nearest objects (its leaders)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import AgentIndex, ObjectType
from llm_assist.scenarios.builtin.traffic import FixedObject, Vehicle

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

PATH_STEP_M = 0.25
"""Resolution of the packed paths [m]."""

LOOKAHEAD_M = 80
"""Length of the corridor searched for a leader [m]."""

WINDOW_STEP_M = 2.0
"""Spacing of the corridor samples [m] (objects are projected onto the nearest segment)."""


@dataclass
class PackedPaths:
    """All vehicle paths resampled at ``PATH_STEP_M`` into padded arrays."""

    xy: FloatArray  # (D, K, 2)
    heading: FloatArray  # (D, K) unwrapped
    vdes: FloatArray  # (D, K)
    length: FloatArray  # (D,)

    def pose(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Position ``(D, 2)`` and unwrapped heading ``(D,)`` of each vehicle at arc length ``s``."""
        d = np.arange(len(s))
        k = np.minimum(np.maximum(s * (1.0 / PATH_STEP_M), 0.0), self.xy.shape[1] - 1.001)
        k0 = k.astype(np.int64)
        f = k - k0
        xy = self.xy[d, k0] * (1 - f)[:, None] + self.xy[d, k0 + 1] * f[:, None]
        h = self.heading[d, k0] * (1 - f) + self.heading[d, k0 + 1] * f
        return xy, h

    def at(self, arr: FloatArray, s: FloatArray) -> FloatArray:
        """Each vehicle's value of a ``(D, K)`` array at the sample nearest arc length ``s``."""
        d = np.arange(len(s))
        k = np.minimum(np.maximum(s * (1.0 / PATH_STEP_M) + 0.5, 0.0), arr.shape[1] - 1)
        return arr[d, k.astype(np.int64)]


def pack_paths(vehicles: Sequence[Vehicle]) -> PackedPaths:
    """Every vehicle's path (extended straight past its end) and desired speed (the limit times
    the driver's factor, capped on curves, anticipating lower caps ahead) at ``PATH_STEP_M``."""
    n_k = max(int(np.ceil((v.path.length + LOOKAHEAD_M + 10) / PATH_STEP_M)) + 2 for v in vehicles)
    d = len(vehicles)
    xy = np.zeros((d, n_k, 2))
    heading = np.zeros((d, n_k))
    vdes = np.zeros((d, n_k))
    q = np.arange(n_k) * PATH_STEP_M
    for i, veh in enumerate(vehicles):
        p = veh.path
        inside = np.minimum(q, p.length)
        h_unwrapped = np.interp(inside, p.s, p.heading)
        beyond = q - inside  # extend straight past the end
        xy[i, :, 0] = np.interp(inside, p.s, p.xy[:, 0]) + beyond * np.cos(h_unwrapped)
        xy[i, :, 1] = np.interp(inside, p.s, p.xy[:, 1]) + beyond * np.sin(h_unwrapped)
        heading[i] = h_unwrapped
        kappa = np.abs(np.gradient(_smooth(h_unwrapped, 8), PATH_STEP_M))
        limit = np.interp(inside, p.s, veh.speed_limit_mps) * veh.driver.speed_factor
        cap = np.sqrt(veh.driver.lat_accel_mps2 / np.maximum(kappa, 1e-6))
        v = np.minimum(np.minimum(limit, cap), veh.max_speed_mps)
        if veh.center_offset_m > 0:  # the ego comes to rest at the end of its path
            v = np.where(q > p.length - veh.length_m, 0.0, v)
        # Anticipate lower caps ahead: v^2(s) <= min_{s' >= s} v^2(s') + 2 b (s' - s).
        b = veh.driver.anticipation_mps2
        w = v**2 + 2 * b * q
        vdes[i] = np.sqrt(np.maximum(np.minimum.accumulate(w[::-1])[::-1] - 2 * b * q, 0.0))
    lengths = np.array([v.path.length for v in vehicles])
    return PackedPaths(xy, heading, vdes, lengths)


def _smooth(x: FloatArray, half_width: int) -> FloatArray:
    """Moving average with edge padding."""
    if half_width <= 0 or len(x) < 3:
        return x
    k = np.ones(2 * half_width + 1) / (2 * half_width + 1)
    return np.convolve(np.pad(x, half_width, mode="edge"), k, mode="valid")


@dataclass
class Obstacles:
    """What the leader search sees: the D vehicles, then the F fixed objects (rows refreshed by
    ``update`` before each search)."""

    d_n: int
    f_states: FloatArray  # (T, F, 7)
    f_valid: BoolArray  # (T, F)
    f_speed: FloatArray  # (T, F)
    xy: FloatArray  # (D + F, 2)
    h: FloatArray
    length: FloatArray
    width: FloatArray
    speed: FloatArray
    alive: BoolArray
    extra: FloatArray  # extra corridor half width (pedestrians)
    is_vehicle: BoolArray

    @staticmethod
    def of(length: FloatArray, width: FloatArray, fixed: Sequence[FixedObject], num_samples: int
           ) -> Obstacles:
        """The table for vehicles of these box sizes and the fixed objects over ``num_samples``."""
        t_n = num_samples
        d_n = len(length)
        f_n = len(fixed)
        m_n = d_n + f_n
        f_states = (np.stack([f.states for f in fixed], 1) if f_n else np.zeros((t_n, 0, 7)))
        f_valid = (np.stack([f.valid for f in fixed], 1) if f_n else np.zeros((t_n, 0), bool))
        f_speed = np.hypot(f_states[..., AgentIndex.VELOCITY_X], f_states[..., AgentIndex.VELOCITY_Y])
        o_xy = np.zeros((m_n, 2))
        o_h = np.zeros(m_n)
        o_len = np.concatenate([length, np.zeros(f_n)])
        o_wid = np.concatenate([width, np.zeros(f_n)])
        o_speed = np.zeros(m_n)
        o_alive = np.zeros(m_n, bool)
        o_extra = np.concatenate([np.zeros(d_n), np.array(
            [0.6 if f.obj_type == ObjectType.PEDESTRIAN else 0.0 for f in fixed])])
        is_vehicle = np.concatenate([np.ones(d_n, bool), np.zeros(f_n, bool)])
        return Obstacles(d_n, f_states, f_valid, f_speed, o_xy, o_h, o_len, o_wid, o_speed,
                         o_alive, o_extra, is_vehicle)

    def update(self, t: int, centre: FloatArray, hdg: FloatArray, v: FloatArray, alive: BoolArray
               ) -> None:
        """Fill the rows for sample ``t``: the vehicles' boxes now, the fixed objects' states."""
        d_n, f_states, f_speed, f_valid = self.d_n, self.f_states, self.f_speed, self.f_valid
        o_xy, o_h, o_len, o_wid = self.xy, self.h, self.length, self.width
        o_speed, o_alive = self.speed, self.alive
        o_xy[:d_n] = centre
        o_xy[d_n:] = f_states[t, :, :2]
        o_h[:d_n] = hdg
        o_h[d_n:] = f_states[t, :, AgentIndex.HEADING]
        o_len[d_n:] = f_states[t, :, AgentIndex.LENGTH]
        o_wid[d_n:] = f_states[t, :, AgentIndex.WIDTH]
        o_speed[:d_n] = v
        o_speed[d_n:] = f_speed[t]
        o_alive[:d_n] = alive
        o_alive[d_n:] = f_valid[t]


def corridor_leaders(
    packed: PackedPaths, centre: FloatArray, hdg: FloatArray, s_c: FloatArray, width: FloatArray,
    length: FloatArray, lat_margin: FloatArray, alive: BoolArray, obs: Obstacles, win: FloatArray,
) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
    """Objects in each vehicle's corridor ahead: ``(vehicle, bumper gap, speed along path)``.

    Candidates are objects within reach, not far behind and (for vehicles) not oncoming; each
    is projected onto the nearest sample of the vehicle's path ahead and kept if its box
    overlaps the vehicle's width there (plus a margin, larger for pedestrians).
    """
    o_xy, o_h, o_len, o_wid = obs.xy, obs.h, obs.length, obs.width
    o_speed, o_alive, o_extra, is_vehicle = obs.speed, obs.alive, obs.extra, obs.is_vehicle
    d_n = len(centre)
    ar = np.arange(d_n)
    kw_all = np.minimum(((s_c[:, None] + win[None, :]) * (1.0 / PATH_STEP_M) + 0.5).astype(np.int64),
                        packed.xy.shape[1] - 1)
    w_all = packed.xy[ar[:, None], kw_all]  # (D, W, 2) corridor samples ahead
    lo = w_all.min(axis=1)
    hi = w_all.max(axis=1)
    # Broad phase: objects near the corridor's bounding box, not far behind, not oncoming.
    reach = (width / 2 + lat_margin + 1.0)[:, None] + (0.5 * np.maximum(o_len, o_wid)
                                                         + o_extra)[None, :]
    ox, oy = o_xy[:, 0][None, :], o_xy[:, 1][None, :]
    cand = ((ox > lo[:, :1] - reach) & (ox < hi[:, :1] + reach)
            & (oy > lo[:, 1:] - reach) & (oy < hi[:, 1:] + reach)
            & o_alive[None, :] & alive[:, None])
    cand[ar, ar] = False
    ch, sh = np.cos(hdg), np.sin(hdg)
    rel_x = ox - centre[:, :1]
    rel_y = oy - centre[:, 1:]
    cand &= rel_x * ch[:, None] + rel_y * sh[:, None] > -8.0
    o_ch, o_sh = np.cos(o_h), np.sin(o_h)
    oncoming = ((ch[:, None] * o_ch[None, :] + sh[:, None] * o_sh[None, :]) < -0.5) \
        & is_vehicle[None, :]
    cand &= ~oncoming
    pi, pm = np.nonzero(cand)
    if not len(pi):
        return pi, np.zeros(0), np.zeros(0)
    r = o_xy[pm][:, None, :] - w_all[pi]
    d2 = r[..., 0] ** 2 + r[..., 1] ** 2
    kmin = np.argmin(d2, axis=1)
    rows = np.arange(len(pi))
    kw = kw_all[pi]
    rr = r[rows, kmin]
    hw = packed.heading[pi, kw[rows, kmin]]
    tx, ty = np.cos(hw), np.sin(hw)
    lon = rr[:, 0] * tx + rr[:, 1] * ty
    lat = np.abs(rr[:, 1] * tx - rr[:, 0] * ty)
    ahead = kmin * WINDOW_STEP_M + lon
    dh = o_h[pm] - hw
    cd, sd = np.abs(np.cos(dh)), np.abs(np.sin(dh))
    side = 0.5 * (o_len[pm] * sd + o_wid[pm] * cd)
    hit = (lat < width[pi] / 2 + side + lat_margin[pi] + o_extra[pm]) & (ahead > 0.0) \
        & (kmin < len(win) - 1)
    pi, pm = pi[hit], pm[hit]
    ext = 0.5 * (o_len[pm] * cd[hit] + o_wid[pm] * sd[hit])
    gap = ahead[hit] - length[pi] / 2 - ext
    v_lead = np.maximum(o_speed[pm] * np.cos(dh[hit]), 0.0)
    return pi, gap, v_lead
