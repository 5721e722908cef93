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
:class:`BlindDetector` does the same for frames that show nothing (:func:`no_picture`: a covered
lens, darkness, an overexposed sensor), which a live sensor's noise keeps from being identical.
"""

from __future__ import annotations

import zlib
from typing import Sequence

import numpy as np

_EPS_S = 1e-6
RELAPSE_WINDOW_S = 30.0
MAX_RELAPSE_FACTOR = 8
# A frame shows nothing when the centre of the view is nearly uniform: black (a covered lens,
# darkness), white (an overexposed sensor) or grey. On the 54,000 frames of the 60 simulated
# walks of the model card (training, tuning and report buildings, belt and hand height) the
# spread between cells never falls under 1.3 grey levels (a dark plain wall filling the view at
# arm's length), on the real JetBot, THETA S and hazard images under 2.8. A covered lens whose
# sensor noise is 3 grey levels spreads about 0.4 at 256 px (the cells average the noise away).
# A view mostly clipped but with something in it (a sunlit window and its bars) still shows it.
NO_PICTURE_SPREAD_GREY = 0.75  # luma spread between the 16 x 16 cells of the view's centre under this
# Or dark and without structure: a covered lens that lets a little light in (a smooth ramp of a few
# grey levels), or a sensor at full gain in the dark (heavy noise, which small frames average less).
# What is left of the cells once a plane is fitted to them: under 1 for those, while the 3 simulated
# and real frames whose centre is that dark (mean under 30 grey levels) keep 9.9 and more.
NO_PICTURE_DARK_GREY = 30.0
NO_PICTURE_DARK_RESIDUAL_GREY = 3.0
# Frames that show nothing are not judged, so the last decision holds: at most this long, whatever
# camera.frozen_after_s allows for frozen frames, before the camera counts as lost.
NO_PICTURE_AFTER_S = 2.0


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


class _Lasting:
    """How long a condition of the frames has lasted, on their capture times, and when to ask the
    source to reopen: once it has lasted ``after_s``, then after every further ``after_s`` (a
    reopened camera showing the same is tried again, at most once per ``after_s``)."""

    def __init__(self, after_s: float):
        self.after_s = after_s
        self.since_s: float | None = None  # capture time of the first frame of the condition, None: it does not hold
        self._reopen_asked_s: float | None = None  # capture time of the frame that last asked for a reopen

    def restart(self, t_s: float | None) -> None:
        self.since_s, self._reopen_asked_s = t_s, None

    def check(self, t_s: float) -> tuple[float | None, bool]:
        """(how long it has lasted, once that is at least ``after_s``, else None; True when to reopen now)."""
        lasted_s = t_s - self.since_s
        if lasted_s + _EPS_S < self.after_s:
            return None, False
        reopen = self._reopen_asked_s is None or t_s - self._reopen_asked_s + _EPS_S >= self.after_s
        if reopen:
            self._reopen_asked_s = t_s
        return lasted_s, reopen


class FrozenDetector:
    """Feed it every new frame; it says when the frames have been identical for ``frozen_after_s``,
    and when to reopen the source (:class:`_Lasting`)."""

    def __init__(self, frozen_after_s: float):
        self.frozen_after_s = frozen_after_s
        self._fingerprint: int | None = None
        self._same = _Lasting(frozen_after_s)

    def update(self, image_bgr: np.ndarray, t_s: float) -> tuple[str | None, bool]:
        """(the problem "frozen: ..." or None, True when the source should be reopened now) for a
        frame captured at ``t_s``."""
        fingerprint = frame_fingerprint(image_bgr)
        if fingerprint != self._fingerprint:
            self._fingerprint = fingerprint
            self._same.restart(t_s)
            return None, False
        same_s, reopen = self._same.check(t_s)
        return (None if same_s is None else f"frozen: identical frames for {same_s:.1f} s"), reopen


def no_picture(image: np.ndarray) -> str | None:
    """Why a frame shows nothing, or None: the central half of the view (inside a fisheye's
    circle) nearly uniform, black (a covered lens, darkness), white (overexposed) or grey; or
    dark with nothing in it beyond a smooth ramp (a covered lens letting a little light in).

    Frames this cannot read (not 8-bit, not gray, BGR or BGRA) are left to the model's checks.
    """
    import cv2

    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
        return None
    h, w = image.shape[:2]
    centre = image[h // 4 : h - h // 4, w // 4 : w - w // 4]
    if centre.size == 0:
        return None
    luma = centre if centre.ndim == 2 else cv2.cvtColor(centre[..., :3], cv2.COLOR_BGR2GRAY)
    cells = cv2.resize(luma, (16, 16), interpolation=cv2.INTER_AREA).astype(np.float64)
    spread, level = float(cells.std()), float(cells.mean())
    if spread < NO_PICTURE_SPREAD_GREY:
        what = ("black: a covered lens or darkness?" if level < 40 else "white: an overexposed sensor?" if level > 215
                else "grey: a covered or fogged lens?")
        return f"the view is uniform ({what} spread {spread:.1f} grey levels)"
    if level < NO_PICTURE_DARK_GREY:
        residual = float((cells.ravel() - _PLANE @ np.linalg.lstsq(_PLANE, cells.ravel(), rcond=None)[0]).std())
        if residual < NO_PICTURE_DARK_RESIDUAL_GREY:
            return (f"the view is dark and shows nothing (mean {level:.0f}, {residual:.1f} grey levels beyond a smooth "
                    "ramp: a covered lens or darkness?)")
    return None


_Y, _X = np.mgrid[0:16, 0:16]
_PLANE = np.stack([np.ones(256), _X.ravel(), _Y.ravel()], axis=1)  # a + b x + c y over the 16 x 16 cells


def first_blind(lenses: Sequence[tuple[str, np.ndarray]]) -> str | None:
    """no_picture's reason for the first (name, lens image) that shows nothing; of several, naming the lens."""
    for name, image in lenses:
        why = no_picture(image)
        if why is not None:
            return f"the {name} lens: {why}" if len(lenses) > 1 else why
    return None


class BlindDetector:
    """Feed it every new frame; it says when every frame for ``blind_after_s`` showed nothing
    (:func:`no_picture`), and when to reopen the source (:class:`_Lasting`). Until then
    ``blind_now`` says whether the latest frame showed nothing: the loop does not infer it."""

    def __init__(self, blind_after_s: float):
        self.blind_after_s = blind_after_s
        self.blind_now = False
        self._blind = _Lasting(blind_after_s)

    def update(self, lenses: Sequence[tuple[str, np.ndarray]], t_s: float) -> tuple[str | None, bool]:
        """(the problem "no picture: ..." or None, True when the source should be reopened now).

        ``lenses``: (name, image) of each lens the model reads from this frame; one that shows nothing
        is enough (a stereo pair with one lens covered cannot be read)."""
        why = first_blind(lenses)
        self.blind_now = why is not None
        if why is None:
            self._blind.restart(None)
            return None, False
        if self._blind.since_s is None:
            self._blind.restart(t_s)
        blind_s, reopen = self._blind.check(t_s)
        return (None if blind_s is None else f"no picture for {blind_s:.1f} s: {why}"), reopen
