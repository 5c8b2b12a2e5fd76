"""A circuit breaker for the LLM backend: stop asking a server that keeps failing.

After ``failures`` consecutive failed requests (timeouts, refused or dropped connections,
server errors: what :class:`~llm_assist.llm.errors.LLMError` marks as a backend fault, not a
reply the parser rejects) the breaker *opens*: for ``cooldown_steps`` planner steps no request
is sent and PDM-Closed drives alone. Then one trial request is let through (half-open); a
success closes the breaker, a failure opens it again at once. The breaker lives as long as its
planner, across scenarios, so a dead server costs at most ``failures`` timeouts before the
planner stops waiting for it, and one more per ``cooldown_steps`` after that.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

__all__ = ["BreakerState", "CircuitBreaker"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class BreakerState:
    """A snapshot for reports.

    Attributes:
        open: Whether requests are being skipped now.
        consecutive_failures: Failed requests in a row.
        opened: How often the breaker has opened.
        skipped_steps: Triggered steps that did not ask because the breaker was open.
    """

    open: bool
    consecutive_failures: int
    opened: int
    skipped_steps: int


class CircuitBreaker:
    """Counts consecutive backend failures by planner step.

    Args:
        failures: Consecutive failures that open the breaker (0 disables it).
        cooldown_steps: Steps it then stays open.
        name: Who is asking (for the log line).
    """

    def __init__(self, failures: int, cooldown_steps: int, name: str = "llm") -> None:
        if failures < 0 or cooldown_steps < 1:
            raise ValueError("need failures >= 0 and cooldown_steps >= 1")
        self.failures = failures
        self.cooldown_steps = cooldown_steps
        self.name = name
        self._consecutive = 0
        self._open_until: int | None = None
        self._opened = 0
        self._skipped = 0
        self._step = 0

    def tick(self) -> None:
        """Advance one planner step (called once per step, triggered or not)."""
        self._step += 1

    def allows(self) -> bool:
        """Whether a request may be sent now; counts a skipped step when it may not."""
        if self._open_until is not None and self._step < self._open_until:
            self._skipped += 1
            return False
        return True

    def record(self, failed: bool) -> None:
        """The outcome of one request."""
        if not failed:
            self._consecutive = 0
            self._open_until = None
            return
        self._consecutive += 1
        half_open = self._open_until is not None  # the trial after a cooldown failed too
        if self.failures and (self._consecutive >= self.failures or half_open):
            self._open_until = self._step + self.cooldown_steps
            self._opened += 1
            if self._opened == 1:
                _log.warning("%s: %d LLM requests failed in a row; not asking for %d steps "
                             "(PDM-Closed drives alone); later openings are not logged",
                             self.name, self._consecutive, self.cooldown_steps)

    @property
    def state(self) -> BreakerState:
        """The current snapshot."""
        is_open = self._open_until is not None and self._step < self._open_until
        return BreakerState(is_open, self._consecutive, self._opened, self._skipped)
