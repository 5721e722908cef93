"""SAFE / UNSAFE from the traversable probability, with thresholds and dwell times (pure).

The way ahead becomes UNSAFE when ``p < t_enter`` has held for ``dwell_enter_s`` and SAFE
again when ``p > t_exit`` has held for ``dwell_exit_s``. Between the two thresholds nothing
changes and both dwell timers restart, so a probability hovering near one threshold never
flips the state back and forth. Times are passed in (the frames' capture times), so the
machine does no I/O and is tested on scripted sequences.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

# Dwell comparisons tolerate float error: 3 Hz ticks land on 0.6 s as 0.6000000000000001.
_EPS_S = 1e-6


class Safety(str, enum.Enum):
    """What the hysteresis says about the way ahead."""

    SAFE = "SAFE"
    UNSAFE = "UNSAFE"


@dataclass(frozen=True)
class HysteresisSettings:
    """The four values of :meth:`walkaid.config.HysteresisConfig.resolved`."""

    t_enter: float
    t_exit: float
    dwell_enter_s: float
    dwell_exit_s: float

    def __post_init__(self) -> None:
        if not 0.0 < self.t_enter < self.t_exit < 1.0:
            raise ValueError(f"need 0 < t_enter ({self.t_enter}) < t_exit ({self.t_exit}) < 1")
        if self.dwell_enter_s < 0 or self.dwell_exit_s < 0:
            raise ValueError("dwell times must not be negative")

    @classmethod
    def from_config(cls, hysteresis_config) -> "HysteresisSettings":
        """Build from a :class:`walkaid.config.HysteresisConfig` (its preset plus overrides)."""
        return cls(**hysteresis_config.resolved())


class Hysteresis:
    """The state machine. Feed it ``update(p, t_s)`` in time order; ``reset()`` after a gap."""

    def __init__(self, settings: HysteresisSettings):
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        """Forget everything: SAFE, no pending dwell (after a camera drop-out)."""
        self.state = Safety.SAFE
        self.state_since_s: float | None = None
        self._pending_since_s: float | None = None

    @property
    def warning_pending(self) -> bool:
        """SAFE, but p has been below ``t_enter`` and the dwell is running: a warning may come."""
        return self.state is Safety.SAFE and self._pending_since_s is not None

    def hold(self) -> None:
        """After a model error: keep the state, and forget a pending all-clear (the way counts as clear
        again only after a whole ``dwell_exit_s`` of good frames after the error). A pending warning is
        kept: the frames on both sides of the error may finish its dwell together."""
        if self.state is Safety.UNSAFE:
            self._pending_since_s = None

    def update(self, traversable_probability: float, t_s: float) -> Safety:
        """Take one probability observed at time ``t_s`` (seconds) and return the state."""
        s = self.settings
        p = traversable_probability
        if self.state is Safety.SAFE:
            toward_other = p < s.t_enter
            dwell_s = s.dwell_enter_s
        else:
            toward_other = p > s.t_exit
            dwell_s = s.dwell_exit_s
        if not toward_other:
            self._pending_since_s = None
            return self.state
        if self._pending_since_s is None:
            self._pending_since_s = t_s
        if t_s - self._pending_since_s + _EPS_S >= dwell_s:
            self.state = Safety.UNSAFE if self.state is Safety.SAFE else Safety.SAFE
            self.state_since_s = t_s
            self._pending_since_s = None
        return self.state
