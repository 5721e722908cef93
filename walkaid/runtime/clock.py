"""Clocks: the loop's only notion of time (seconds, monotonic).

:class:`SystemClock` is wall time for the live aid; :class:`VirtualClock` jumps straight to
each deadline, so a replay runs as fast as the model allows and tests run an hour in
milliseconds. Frame capture times, hysteresis dwell and warning schedules all use the
same clock; stage timings (how long the computer took) are measured separately with
``time.perf_counter``.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on a monotonic scale."""

    def sleep_until(self, deadline_s: float, interrupt: threading.Event | None = None) -> None:
        """Return at ``deadline_s`` or as soon as ``interrupt`` is set."""


class SystemClock:
    """``time.monotonic``, or with ``start_s`` the seconds since it was made counted from there (a
    replay paced as live reads walk time); sleeping is interruptible (Ctrl-C, SIGTERM)."""

    def __init__(self, start_s: float | None = None):
        self._offset_s = 0.0 if start_s is None else start_s - time.monotonic()

    def now(self) -> float:
        return time.monotonic() + self._offset_s

    def sleep_until(self, deadline_s: float, interrupt: threading.Event | None = None) -> None:
        delay = deadline_s - self.now()
        if delay <= 0:
            return
        if interrupt is None:
            time.sleep(delay)
        else:
            interrupt.wait(delay)


class VirtualClock:
    """A clock that only moves when told: ``sleep_until`` jumps, ``advance`` simulates work."""

    def __init__(self, start_s: float = 0.0):
        self._now_s = float(start_s)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._now_s

    def advance(self, seconds: float) -> None:
        with self._lock:
            self._now_s += max(0.0, seconds)

    def sleep_until(self, deadline_s: float, interrupt: threading.Event | None = None) -> None:
        with self._lock:
            self._now_s = max(self._now_s, deadline_s)
