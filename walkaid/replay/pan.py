"""The directional-cue study (``walkaid tune-pan``): does the pan point to the hazard's side?

An offline experiment beside :mod:`walkaid.replay.tune`, not part of the live aid: it replays
simulated walks through the live loop with ``audio.directional_cue`` on and pairs every hazard
sound with the simulator's truth. The cue is off by default and should be switched on only if
it points to the hazard's side at least :data:`PAN_REQUIRED_ACCURACY` of the time, and more
often than a pan that always points the same way (the floor: on walks whose hazards are mostly
on one side, "always left" can reach 80% too). The ceiling, a pan from the truth's bearing, is
right every time. The pan
maths itself is in :mod:`walkaid.runtime.direction`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

# A hazard within this many degrees of straight ahead has no side to point to.
CENTRE_BEARING_DEG = 10.0
PAN_REQUIRED_ACCURACY = 0.8


@dataclass(frozen=True)
class PanMeasurement:
    """How often the hazard sound was panned to the side the hazard was on."""

    hazard_sounds: int  # hazard sounds played while the truth had a hazard off-centre
    correct: int
    walks: int
    on_left: int = 0  # of those, with the hazard on the walker's left

    @property
    def accuracy(self) -> float:
        return self.correct / self.hazard_sounds if self.hazard_sounds else float("nan")

    @property
    def constant_accuracy(self) -> float:
        """The floor: the better of always panning left and always panning right, on the same sounds."""
        return max(self.on_left, self.hazard_sounds - self.on_left) / self.hazard_sounds if self.hazard_sounds else float("nan")

    @property
    def recommend_on(self) -> bool:
        return self.hazard_sounds > 0 and self.accuracy >= PAN_REQUIRED_ACCURACY and self.accuracy > self.constant_accuracy


def pan_points_to(pan: float, hazard_bearing_deg: float) -> bool | None:
    """Whether ``pan`` points to the hazard's side; None when the hazard is straight ahead.

    Bearing follows truth.csv: > 0 means the hazard is to the walker's LEFT (pan < 0).
    """
    if not math.isfinite(hazard_bearing_deg) or abs(hazard_bearing_deg) < CENTRE_BEARING_DEG:
        return None
    return (pan < 0) if hazard_bearing_deg > 0 else (pan > 0)


def score_pans(samples: Iterable[tuple[float, float]], walks: int = 1) -> PanMeasurement:
    """Score (pan, hazard_bearing_deg) pairs, one per hazard sound played."""
    counted = correct = left = 0
    for pan, bearing_deg in samples:
        verdict = pan_points_to(pan, bearing_deg)
        if verdict is None:
            continue
        counted += 1
        correct += bool(verdict)
        left += bearing_deg > 0
    return PanMeasurement(counted, correct, walks, left)


def measure_pan(walk_paths: Sequence[str], config, model_path: str | None = None, model=None) -> PanMeasurement:
    """Replay simulated walks through the live loop with the cue on and score its pans.

    Every hazard sound the loop starts is paired with the simulator's truth for the frame it
    was decided on (``hazard_bearing_deg``); hazards within ``CENTRE_BEARING_DEG`` of straight
    ahead are not counted. Needs walks with truth.csv and a trained model (``model_path``,
    default ``config.model.path``, or an already loaded ``model``).
    """
    from walkaid.errors import UserError
    from walkaid.replay.inputs import refuse_repeated_walks
    from walkaid.runtime.audio import NullSink
    from walkaid.runtime.clock import VirtualClock
    from walkaid.runtime.loop import Loop, build_loop_parts
    from walkaid.runtime.model import load_model
    from walkaid.runtime.scheduler import Sound
    from walkaid.runtime.sources import WalkSource

    config = config.model_copy(deep=True)
    config.audio.directional_cue = True
    refuse_repeated_walks(walk_paths)
    sources = []  # every walk opened before the model loads: a wrong one is the first and only line
    for walk_path in walk_paths:
        clock = VirtualClock()
        source = WalkSource(walk_path, clock)
        if source.walk.truth is None or source.walk.truth_source != "simulator":  # a hazards.csv knows no bearing
            found = "a hazards.csv, which says when, not where" if source.walk.truth is not None else "no truth.csv"
            raise UserError(f"{walk_path}: {found} (measuring the directional cue needs simulated walks, whose "
                            "truth.csv holds each hazard's bearing)")
        sources.append((clock, source))
    if model is None:
        model = load_model(model_path or config.model.path, threads=config.model.threads)
    samples: list[tuple[float, float]] = []
    for clock, source in sources:
        truth = source.walk.truth
        bearing_by_frame = {int(f): float(b) for f, b in zip(truth["frame"], truth["hazard_bearing_deg"])}
        records = []
        loop = Loop(source=source, clock=clock, observers=[records.append],
                    **build_loop_parts(config, model=model, sink=NullSink()))
        source.open()
        try:
            loop.start(config.rate.inference_hz)
        finally:
            source.close()
        for record in records:
            if record.sound in (Sound.HAZARD.value, Sound.URGENT.value) and record.frame_index is not None:
                samples.append((record.pan, bearing_by_frame.get(record.frame_index, float("nan"))))
    return score_pans(samples, walks=len(walk_paths))


def format_measurement(result: PanMeasurement) -> str:
    """One line: the share of hazard sounds panned to the hazard's side, and the verdict."""
    if not result.hazard_sounds:
        return f"{result.walks} walk(s): no hazard sound played with an off-centre hazard ahead: nothing to score"
    verdict = "switch it on" if result.recommend_on else "leave it off"
    left = result.on_left / result.hazard_sounds
    return (f"{result.walks} walk(s), {result.hazard_sounds} hazard sounds with an off-centre hazard: pan pointed "
            f"to the hazard's side {100 * result.accuracy:.1f}% of the time (needs {100 * PAN_REQUIRED_ACCURACY:.0f}% "
            f"and more than a constant pan; always left {100 * left:.1f}%, always right {100 * (1 - left):.1f}%, "
            f"the truth's bearing 100%): {verdict} (audio.directional_cue)")
