"""When the aid is in a fault, and when a camera is frozen (pure state machines fed with times).

The loop finds at most one *problem* per tick (camera lost or frozen, model error, sound
output lost). :class:`FaultDebounce` turns problems into a fault that starts with the first
problem and ends only after ``recover_after_s`` without one, so a slow or flickering camera
gives one fault and one recovery rather than a stream of both (and the scheduler one fault
sound, repeated, and one "recovered"). A fault of the same kind (camera lost, model error, ...)
that comes back within ``RELAPSE_WINDOW_S`` of its recovery is a relapse: each relapse doubles
the time without a problem the next recovery needs (up to ``MAX_RELAPSE_FACTOR`` times), so a
problem that recurs a little more slowly than ``recover_after_s`` gives one steady fault, not
"recovered" and "fault" in turn. :class:`FrozenDetector` calls a source frozen when its
frames stay bit-identical for ``frozen_after_s``: a live sensor's noise changes every frame,
so identical frames mean a stuck driver, an unplugged camera OpenCV keeps repeating, or a
video of one still image. It is the only place that rule lives: the loop feeds it every frame
of every source and asks the source to reopen when it says so (only a camera can).
"""

from __future__ import annotations

import zlib

import numpy as np

_EPS_S = 1e-6
RELAPSE_WINDOW_S = 30.0
MAX_RELAPSE_FACTOR = 8


def frame_fingerprint(image: np.ndarray) -> int:
    """A cheap checksum of a subsample: a live sensor's noise changes it every frame."""
    return zlib.crc32(np.ascontiguousarray(image[::4, ::4]).data)


def _kind(problem: str) -> str:
    return problem.split(":")[0]


class FaultDebounce:
    """Call :meth:`update` once per tick with that tick's problem (or None)."""

    def __init__(self, recover_after_s: float):
        self.recover_after_s = recover_after_s
        self.fault: str | None = None  # the problem that started or last renewed the fault
        self.since_s: float | None = None  # when the fault started
        self._clear_since_s: float | None = None
        self._recovered_s: float | None = None  # when the last fault cleared
        self._recovered_kind: str | None = None  # and its kind: the text before the first ":"
        self.relapse_factor = 1  # the next recovery needs recover_after_s times this

    @property
    def needed_clear_s(self) -> float:
        """How long without a problem the current fault needs to clear."""
        return self.recover_after_s * self.relapse_factor

    def update(self, now_s: float, problem: str | None) -> tuple[str | None, bool]:
        """Returns (the fault now or None, True when it started this tick)."""
        if problem is not None:
            started = self.fault is None
            if started:
                self.since_s = now_s
                relapse = (self._recovered_s is not None and now_s - self._recovered_s < RELAPSE_WINDOW_S
                           and _kind(problem) == self._recovered_kind)
                self.relapse_factor = min(2 * self.relapse_factor, MAX_RELAPSE_FACTOR) if relapse else 1
            self.fault, self._clear_since_s = problem, None
            return problem, started
        if self.fault is None:
            return None, False
        if self._clear_since_s is None:
            self._clear_since_s = now_s
        if now_s - self._clear_since_s + _EPS_S >= self.needed_clear_s:
            self._recovered_s, self._recovered_kind = now_s, _kind(self.fault)
            self.fault = self.since_s = self._clear_since_s = None
            return None, False
        return self.fault, False


class FrozenDetector:
    """Feed it every new frame; it says when the frames have been identical for ``frozen_after_s``,
    and when to reopen the source: once they first count as frozen, then after every further
    ``frozen_after_s`` of identical frames (a reopened camera still showing the same picture is
    tried again, at most once per ``frozen_after_s``)."""

    def __init__(self, frozen_after_s: float):
        self.frozen_after_s = frozen_after_s
        self._fingerprint: int | None = None
        self._since_s = 0.0  # capture time of the first of the identical frames
        self._reopen_asked_s: float | None = None  # capture time of the frame that last asked for a reopen

    def update(self, image_bgr: np.ndarray, t_s: float) -> tuple[str | None, bool]:
        """(the problem "frozen: ..." or None, True when the source should be reopened now) for a
        frame captured at ``t_s``."""
        fingerprint = frame_fingerprint(image_bgr)
        if fingerprint != self._fingerprint:
            self._fingerprint, self._since_s, self._reopen_asked_s = fingerprint, t_s, None
            return None, False
        same_s = t_s - self._since_s
        if same_s + _EPS_S < self.frozen_after_s:
            return None, False
        reopen = self._reopen_asked_s is None or t_s - self._reopen_asked_s + _EPS_S >= self.frozen_after_s
        if reopen:
            self._reopen_asked_s = t_s
        return f"frozen: identical frames for {same_s:.1f} s", reopen
