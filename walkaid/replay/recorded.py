"""The live loop over a recorded p(t): one walk's frames and the p the network gave them, replayed
through the same loop as ``walkaid run`` with a stand-in for the network, so any setting, and the
ceiling and the floors (the truth, p = 0, p = 1), are scored exactly as the model was, in a
fraction of the time. ``walkaid tune``, ``walkaid replay`` and ``walkaid evaluate warnings`` use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from walkaid.errors import UserError
from walkaid.replay.metrics import definitions_for, evaluate
from walkaid.runtime.hysteresis import Hysteresis, HysteresisSettings
from walkaid.runtime.sources import PacedSource, TimedImage


# The recorded p of a frame the live loop did not infer, by why (TickRecord.held). The recorded loop is handed,
# for each frame, a 2 x 2 picture holding its index and that code, and replays the live loop's verdict with
# _RecordedFrozen and _RecordedBlind in place of its frozen and no-picture detectors: held where and as live.
NOT_INFERRED = -1.0  # showed nothing, the fault not yet due: the last decision holds
FROZEN = -2.0  # frozen, or nothing shown for too long: a camera problem, and not a fresh frame
CAMERA_LOST = -3.0  # another camera problem (too small, the source lost): a problem, yet a fresh frame
SETTING_HELD = -4.0  # refused by a setting before any frame was inferred
HELD_P = {"no picture": NOT_INFERRED, "frozen": FROZEN, "camera": CAMERA_LOST, "setting": SETTING_HELD}
INDEX_SIDE_PX = 2  # each recorded frame's picture; CAMERA_LOST ones are 1 x 1, under the recorded loop's least side


def recorded_p(record) -> float:
    """What a trace keeps of a tick's frame: its p, NaN for a model error, or why it was held (:data:`HELD_P`)."""
    if record.held is not None:
        return HELD_P[record.held]
    return math.nan if record.p is None else float(record.p)


def _picture(frame: int, p: float) -> np.ndarray:
    """The recorded loop's "image" of a frame: its index, and (beside it) the code of why it was held, if it was."""
    if p == CAMERA_LOST:
        return np.full((1, 1), frame, np.int64)  # too small: a camera problem at once, as live
    picture = np.full((INDEX_SIDE_PX, INDEX_SIDE_PX), frame, np.int64)
    picture[0, 1] = p if p in (NOT_INFERRED, FROZEN) else 0
    return picture


class _RecordedFrozen:
    """The live FrozenDetector's verdict, replayed: a frame recorded FROZEN is a problem at once."""

    def update(self, picture: np.ndarray, t_s: float) -> tuple[str | None, bool]:
        return ("frozen or showing nothing when p(t) was recorded" if picture.size > 1 and picture[0, 1] == FROZEN
                else None), False


class _RecordedBlind:
    """The live BlindDetector's verdict, replayed: a frame recorded NOT_INFERRED is held, no problem yet."""

    blind_now = False

    def update(self, lenses, t_s: float) -> tuple[str | None, bool]:
        picture = lenses[0][1]
        self.blind_now = bool(picture.size > 1 and picture[0, 1] == NOT_INFERRED)
        return None, False


@dataclass
class Trace:
    """One walk's recorded loop: the frames the ticks met and their p (NaN = model error; the codes of
    :data:`HELD_P` = not inferred, and why: :func:`recorded_p`)."""

    name: str
    frame: np.ndarray  # int64 (F,) frame indices, in tick order
    source_t_s: np.ndarray  # float64 (F,) their times in the walk
    p: np.ndarray  # float64 (F,)
    truth: np.ndarray
    first_t_s: float


class RecordedModel:
    """Stands in for the network: the frame's recorded p (the source hands it the frame index).

    A frame whose recorded p is NaN (the model failed on it) fails again, as a model error.
    """

    input_size = 1
    channels = 1

    def __init__(self, p_by_frame: dict[int, float]):
        self.p_by_frame = p_by_frame

    def initial_state(self):
        return None

    def step(self, frame_index, state):
        p = self.p_by_frame[int(frame_index)]
        if p == SETTING_HELD:
            raise UserError("a setting refused this frame when p(t) was recorded")
        if not math.isfinite(p):
            raise RuntimeError("the model failed on this frame when p(t) was recorded")
        return p, state, (0.0, 0.0, 0.0)


def recorded_parts(config) -> dict[str, Any]:
    """The live loop's parts for :func:`simulate_ticks` (which gives each trace its own RecordedModel): no sound device."""
    from walkaid.runtime.audio import NullSink
    from walkaid.runtime.loop import build_loop_parts

    parts = build_loop_parts(config, model=RecordedModel({}), preprocess=lambda image: int(image[0, 0]), sink=NullSink())
    return {**parts, "min_frame_side_px": INDEX_SIDE_PX, "lens_rects": None}  # its "frames" are frame indices and codes


def simulate_ticks(trace: Trace, config, settings: HysteresisSettings, parts: dict[str, Any],
                   observers: Sequence[Callable] = ()) -> dict[str, np.ndarray]:
    """Run the live loop over ``trace`` with ``settings``, a :class:`RecordedModel` answering each frame with the
    trace's p; per-tick arrays for :func:`evaluate` (``observers`` see every TickRecord too)."""
    from walkaid.runtime.clock import VirtualClock
    from walkaid.runtime.loop import Loop
    from walkaid.runtime.scheduler import SchedulerSettings, WarningScheduler

    clock = VirtualClock(start_s=trace.first_t_s)
    # Each "image" holds its frame index (:func:`_picture`), which recorded_parts' preprocessing hands to the RecordedModel.
    frames = [TimedImage(int(f), float(t), _picture(int(f), p)) for f, t, p in zip(trace.frame, trace.source_t_s, trace.p.tolist())]
    source = PacedSource(f"trace {trace.name}", lambda: frames, clock)
    ticks: dict[str, list] = {"t_s": [], "frame": [], "p": [], "unsafe": []}

    def observe(record) -> None:
        ticks["t_s"].append(record.t_s)
        ticks["frame"].append(-1 if record.frame_index is None else record.frame_index)
        ticks["p"].append(math.nan if record.p is None else record.p)
        ticks["unsafe"].append(record.state == "UNSAFE")

    scheduler = WarningScheduler(SchedulerSettings.from_config(config.audio), parts["sounds"].durations_s)
    model = RecordedModel(dict(zip(trace.frame.tolist(), trace.p.tolist())))
    loop = Loop(source=source, clock=clock, observers=[observe, *observers],
                **{**parts, "model": model, "hysteresis": Hysteresis(settings), "scheduler": scheduler,
                   "camera_rules": (_RecordedFrozen(), _RecordedBlind())})
    source.open()
    loop.start(config.rate.inference_hz)
    return {k: np.asarray(v) for k, v in ticks.items()}


def reference_rows(trace: Trace, config, settings: HysteresisSettings, parts: dict[str, Any]) -> dict[str, dict]:
    """:func:`evaluate` of the ceiling and the two floors through the live loop, as :func:`simulate_ticks`
    runs the model's p: the truth as p (1 where the corridor is free to the horizon, else 0), p = 0 and
    p = 1, at the frames the model's loop saw (so a camera gap or a fault counts for them as for it)."""
    from walkaid.horizon import truth_traversable

    free = dict(zip(trace.truth["frame"].tolist(), truth_traversable(trace.truth).astype(float).tolist()))
    rows = {"oracle": free, "always_unsafe": dict.fromkeys(free, 0.0), "never_unsafe": dict.fromkeys(free, 1.0)}
    out = {}
    for name, p_by_frame in rows.items():
        p = np.array([q if q in HELD_P.values() else p_by_frame[int(f)] for f, q in zip(trace.frame, trace.p)])
        row = Trace(trace.name, trace.frame, trace.source_t_s, p, trace.truth, trace.first_t_s)
        out[name] = evaluate(truth=trace.truth, definitions=definitions_for(settings.dwell_exit_s, config.rate.inference_hz),
                             **simulate_ticks(row, config, settings, parts))
    return out
