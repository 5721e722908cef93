"""The live loop over a recorded p(t): one walk's frames and the p the network gave them, replayed
through the same loop as ``walkaid run`` with a stand-in for the network, so any setting, and the
ceiling and the floors (the truth, p = 0, p = 1), are scored exactly as the model was, in a
fraction of the time. ``walkaid tune``, ``walkaid replay`` and ``walkaid evaluate warnings`` use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from walkaid.replay.metrics import evaluate
from walkaid.runtime.hysteresis import Hysteresis, HysteresisSettings
from walkaid.runtime.sources import PacedSource, TimedImage


# The recorded p of a frame the live loop's camera rules held, not inferred: one that showed nothing, the
# fault not yet due (the recorded loop is handed NO_PICTURE_IMAGE for it, which its own rules hold the same
# way, so its fault comes after the same time), and one held by a camera problem (frozen, too small, no
# picture for too long: handed LOST_IMAGE, smaller than the recorded loop's least side, a problem at once).
NOT_INFERRED = -1.0
CAMERA_LOST = -2.0
HELD_P = {"no picture": NOT_INFERRED, "camera": CAMERA_LOST}
NO_PICTURE_IMAGE = np.zeros((64, 64, 3), np.uint8)
LOST_IMAGE = np.zeros((1, 1), np.int64)
INDEX_SIDE_PX = 2  # each recorded frame is its index in a 2 x 2 picture


def recorded_p(record) -> float:
    """What a trace keeps of a tick's frame: its p, NaN for a model error, or why the camera rules held it."""
    if record.held is not None:
        return HELD_P[record.held]
    return math.nan if record.p is None else float(record.p)


@dataclass
class Trace:
    """One walk's recorded loop: the frames the ticks met and their p (NaN = model error; :data:`NOT_INFERRED`
    and :data:`CAMERA_LOST` = held by the camera rules: :func:`recorded_p`)."""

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
        if not math.isfinite(p):
            raise RuntimeError("the model failed on this frame when p(t) was recorded")
        return p, state, (0.0, 0.0, 0.0)


def recorded_parts(config) -> dict[str, Any]:
    """The live loop's parts for :func:`simulate_ticks` (which gives each trace its own RecordedModel): no sound device."""
    from walkaid.runtime.audio import NullSink
    from walkaid.runtime.loop import build_loop_parts

    parts = build_loop_parts(config, model=RecordedModel({}), preprocess=lambda image: int(image[0, 0]), sink=NullSink())
    return {**parts, "min_frame_side_px": INDEX_SIDE_PX}  # its "frames" are frame indices, not pictures


def simulate_ticks(trace: Trace, config, settings: HysteresisSettings, parts: dict[str, Any]) -> dict[str, np.ndarray]:
    """Run the live loop over ``trace`` with ``settings``, a :class:`RecordedModel` answering each frame with the
    trace's p; per-tick arrays for :func:`evaluate`."""
    from walkaid.runtime.clock import VirtualClock
    from walkaid.runtime.loop import Loop
    from walkaid.runtime.scheduler import SchedulerSettings, WarningScheduler

    clock = VirtualClock(start_s=trace.first_t_s)
    # Each "image" is its frame index (1 x 1), which recorded_parts' preprocessing hands to the RecordedModel.
    pictures = {NOT_INFERRED: NO_PICTURE_IMAGE, CAMERA_LOST: LOST_IMAGE}
    frames = [TimedImage(int(f), float(t), pictures.get(p, np.full((INDEX_SIDE_PX, INDEX_SIDE_PX), f, np.int64)))
              for f, t, p in zip(trace.frame, trace.source_t_s, trace.p.tolist())]
    source = PacedSource(f"trace {trace.name}", lambda: frames, clock)
    ticks: dict[str, list] = {"t_s": [], "frame": [], "p": [], "unsafe": []}

    def observe(record) -> None:
        ticks["t_s"].append(record.t_s)
        ticks["frame"].append(-1 if record.frame_index is None else record.frame_index)
        ticks["p"].append(math.nan if record.p is None else record.p)
        ticks["unsafe"].append(record.state == "UNSAFE")

    scheduler = WarningScheduler(SchedulerSettings.from_config(config.audio), parts["sounds"].durations_s)
    model = RecordedModel(dict(zip(trace.frame.tolist(), trace.p.tolist())))
    loop = Loop(source=source, clock=clock, observers=[observe],
                **{**parts, "model": model, "hysteresis": Hysteresis(settings), "scheduler": scheduler})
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
        p = np.array([q if q in (NOT_INFERRED, CAMERA_LOST) else p_by_frame[int(f)] for f, q in zip(trace.frame, trace.p)])
        row = Trace(trace.name, trace.frame, trace.source_t_s, p, trace.truth, trace.first_t_s)
        out[name] = evaluate(truth=trace.truth, **simulate_ticks(row, config, settings, parts))
    return out
