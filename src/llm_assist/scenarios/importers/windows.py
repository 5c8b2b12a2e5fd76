"""Cutting logs into scenario windows: history samples, then the simulated iterations."""

from __future__ import annotations

import math
from dataclasses import dataclass

from llm_assist.core.units import DT_S, NUM_HISTORY_SAMPLES, SCENARIO_DURATION_S


@dataclass(frozen=True, slots=True)
class WindowConfig:
    """Scenario length and how windows are laid over a log.

    Attributes:
        duration_s: Simulated length of a scenario (nuPlan: 15 s = 150 iterations). Shorter logs
            give shorter scenarios (Waymo: 9.1 s).
        history_samples: Samples before iteration 0 (nuPlan: 20 = 2 s); fewer when the log
            cannot hold them and ``min_iterations``.
        stride_s: Distance between consecutive windows' iteration 0; None cuts one window.
        min_iterations: Shortest acceptable scenario [iterations].
        start_s: Time of the first window's iteration 0 from the log start; None puts it as early
            as the history allows.
        split: Cut a log longer than one window into several full-length windows, as nuPlan
            cuts 15 s scenarios out of longer logs: from the first possible start, evenly
            spread, the last ending ``split_min_tail_s`` before the log's end (the expert's
            derivatives are least reliable at a log's edges; replaying the last second fails
            comfort), as few as cover everything in between; a window is added only for more
            than ``split_min_tail_s`` of new log. They overlap unless the log is a whole
            number of windows. Exclusive with ``stride_s``.
        split_min_tail_s: See ``split``.
    """

    duration_s: float = SCENARIO_DURATION_S
    history_samples: int = NUM_HISTORY_SAMPLES
    stride_s: float | None = None
    min_iterations: int = 20
    start_s: float | None = None
    split: bool = False
    split_min_tail_s: float = 1.0

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError("WindowConfig.duration_s must be > 0")
        if self.history_samples < 0:
            raise ValueError("WindowConfig.history_samples must be >= 0")
        if self.stride_s is not None and not self.stride_s > 0:
            raise ValueError("WindowConfig.stride_s must be > 0 or None")
        if self.min_iterations < 2:
            raise ValueError("WindowConfig.min_iterations must be >= 2")
        if self.start_s is not None and self.start_s < 0:
            raise ValueError("WindowConfig.start_s must be >= 0")
        if self.split_min_tail_s < 0:
            raise ValueError("WindowConfig.split_min_tail_s must be >= 0")
        if self.split and self.stride_s is not None:
            raise ValueError("WindowConfig: split and stride_s are exclusive")


DEFAULT_WINDOW = WindowConfig()


@dataclass(frozen=True, slots=True)
class Window:
    """One scenario window of a log: samples ``[start, start + num_history + num_iterations)``.

    Attributes:
        start: First (history) sample index in the log.
        num_history: Samples before iteration 0.
        num_iterations: Simulated iterations.
    """

    start: int
    num_history: int
    num_iterations: int

    @property
    def stop(self) -> int:
        """One past the last sample index."""
        return self.start + self.num_history + self.num_iterations

    @property
    def iteration0(self) -> int:
        """Log index of iteration 0."""
        return self.start + self.num_history


def plan_windows(num_samples: int, config: WindowConfig = DEFAULT_WINDOW, dt_s: float = DT_S
                 ) -> list[Window]:
    """Windows over a log of ``num_samples`` samples at ``dt_s``.

    A log long enough for ``history + duration`` gives full windows (several with ``stride_s``
    or ``split``);
    a shorter log gives one window with the full history if that leaves ``min_iterations``,
    else with as much history as possible; a log shorter than ``min_iterations + 1`` gives none.
    """
    wanted = max(2, round(config.duration_s / dt_s))
    hist = config.history_samples
    if num_samples < config.min_iterations + 1:
        return []
    first_i0 = hist if config.start_s is None else max(hist, round(config.start_s / dt_s))
    if first_i0 + wanted <= num_samples and config.split:
        tail = round(config.split_min_tail_s / dt_s)
        rest = num_samples - first_i0 - wanted - tail  # samples after the first window
        count = 1 + math.ceil(max(0, rest - tail) / wanted)
        last_i0 = max(first_i0, min(num_samples - wanted - tail, first_i0 + (count - 1) * wanted))
        span = last_i0 - first_i0
        starts = [first_i0 + round(k * span / (count - 1)) if count > 1 else first_i0
                  for k in range(count)]
        return [Window(i0 - hist, hist, wanted) for i0 in starts]
    if first_i0 + wanted <= num_samples:
        stride = None if config.stride_s is None else max(1, round(config.stride_s / dt_s))
        out = []
        i0 = first_i0
        while i0 + wanted <= num_samples:
            out.append(Window(i0 - hist, hist, wanted))
            if stride is None:
                break
            i0 += stride
        return out
    # Short log: keep the history if enough iterations remain, else trade history for iterations.
    i0 = min(first_i0, max(0, num_samples - config.min_iterations))
    i0 = max(i0, min(hist, num_samples - config.min_iterations))
    n_hist = min(hist, i0)
    return [Window(i0 - n_hist, n_hist, min(wanted, num_samples - i0))]
