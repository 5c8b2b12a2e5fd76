"""A vehicle's own stops in the traffic simulation: red (and catchable yellow) lights at the
start of signalised connectors, stop signs (stop, dwell, go) and scripted holds. Each adds the
front-bumper position a vehicle must stay behind to ``stop_at``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import TrafficLightStatus
from llm_assist.scenarios.builtin.traffic import Vehicle

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


@dataclass
class LightStops:
    """Where the vehicles' paths enter signalised connectors (red-light runners have none)."""

    veh: IntArray
    s: FloatArray  # stop line (front bumper) along the vehicle's path
    col: IntArray  # column of the light in the light status table
    committed: BoolArray  # passed the line on yellow: goes on whatever comes next

    @staticmethod
    def of(vehicles: Sequence[Vehicle], light_ids: Sequence[str]) -> LightStops:
        """The stops of the lights whose connector ids are ``light_ids``' columns."""
        col = {cid: k for k, cid in enumerate(light_ids)}
        ls_veh, ls_s, ls_col = [], [], []
        for i, veh in enumerate(vehicles):
            if veh.ignore_lights:
                continue
            for s_m, cid in veh.light_stops:
                if cid in col:
                    ls_veh.append(i)
                    ls_s.append(s_m)
                    ls_col.append(col[cid])
        return LightStops(np.array(ls_veh, np.int64), np.array(ls_s), np.array(ls_col, np.int64),
                          np.zeros(len(ls_veh), bool))

    def stop(self, stop_at: FloatArray, light_status: npt.NDArray[np.int8], t: int,
             front: FloatArray, v: FloatArray, yellow: FloatArray) -> None:
        """Stop at red, and at yellow unless stopping would take more than ``yellow``."""
        if not len(self.veh):
            return
        status = light_status[t, self.col]
        vi = self.veh
        gap_l = self.s - front[vi]
        before = gap_l > -0.5
        need_l = np.where(gap_l > 0.3, v[vi] ** 2 / (2 * np.maximum(gap_l, 0.3)), np.inf)
        is_yellow = status == TrafficLightStatus.YELLOW
        is_red = status == TrafficLightStatus.RED
        self.committed |= is_yellow & before & (need_l > yellow[vi])
        self.committed &= ~(status == TrafficLightStatus.GREEN)
        stop = before & (is_red | is_yellow) & ~self.committed
        np.minimum.at(stop_at, vi[stop], self.s[stop])


@dataclass
class StopSigns:
    """Stop lines of stop signs on the vehicles' paths; each is approached (state 0), dwelt at
    (1) and then released (2)."""

    veh: IntArray
    s: FloatArray
    dwell: FloatArray
    state: npt.NDArray[np.int8]
    since: FloatArray  # when the dwell started

    @staticmethod
    def of(vehicles: Sequence[Vehicle]) -> StopSigns:
        """The stop signs of every vehicle."""
        ss_veh = np.array([i for i, veh in enumerate(vehicles) for _ in veh.stop_signs], np.int64)
        ss_s = np.array([sv for veh in vehicles for sv, _ in veh.stop_signs])
        ss_dwell = np.array([w for veh in vehicles for _, w in veh.stop_signs])
        ss_state = np.zeros(len(ss_veh), np.int8)
        ss_since = np.zeros(len(ss_veh))
        return StopSigns(ss_veh, ss_s, ss_dwell, ss_state, ss_since)

    def stop(self, stop_at: FloatArray, front: FloatArray, v: FloatArray, time_s: float) -> None:
        """Stop at the line, dwell, then go."""
        if not len(self.veh):
            return
        gap_s = self.s - front[self.veh]
        arrived = (self.state == 0) & (gap_s < 3.0) & (v[self.veh] < 0.2)
        self.state[arrived] = 1
        self.since[arrived] = time_s
        done = (self.state == 1) & (time_s - self.since >= self.dwell)
        self.state[done] = 2
        active = (self.state < 2) & (gap_s > -1.0)
        np.minimum.at(stop_at, self.veh[active], self.s[active])


@dataclass(frozen=True)
class Holds:
    """The vehicles' scripted holds (``traffic.Hold``)."""

    veh: IntArray
    s: FloatArray
    from_s: FloatArray
    until_s: FloatArray

    @staticmethod
    def of(vehicles: Sequence[Vehicle]) -> Holds:
        """The holds of every vehicle."""
        h_veh = np.array([i for i, veh in enumerate(vehicles) for _ in veh.holds], np.int64)
        h_s = np.array([h.s_m for veh in vehicles for h in veh.holds])
        h_from = np.array([h.from_s for veh in vehicles for h in veh.holds])
        h_until = np.array([h.until_s for veh in vehicles for h in veh.holds])
        return Holds(h_veh, h_s, h_from, h_until)

    def stop(self, stop_at: FloatArray, time_s: float) -> None:
        """Stay behind the hold's point while it is active."""
        if not len(self.veh):
            return
        active = (time_s >= self.from_s) & (time_s < self.until_s)
        np.minimum.at(stop_at, self.veh[active], self.s[active])


@dataclass(frozen=True)
class OwnStops:
    """Every vehicle's own stops: lights, stop signs and holds."""

    lights: LightStops
    signs: StopSigns
    holds: Holds

    @staticmethod
    def of(vehicles: Sequence[Vehicle], light_ids: Sequence[str]) -> OwnStops:
        """The stops of every vehicle (``light_ids``: connector ids of the light columns)."""
        return OwnStops(LightStops.of(vehicles, light_ids), StopSigns.of(vehicles),
                        Holds.of(vehicles))

    def stop_at(self, light_status: npt.NDArray[np.int8], t: int, time_s: float,
                front: FloatArray, v: FloatArray, yellow: FloatArray) -> FloatArray:
        """Nearest front-bumper stop position ahead of each vehicle at sample ``t`` (inf: none)."""
        stop_at = np.full(len(front), np.inf)
        self.lights.stop(stop_at, light_status, t, front, v, yellow)
        self.signs.stop(stop_at, front, v, time_s)
        self.holds.stop(stop_at, time_s)
        return stop_at
