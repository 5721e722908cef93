"""The fixed-rate loop: frame -> preprocess -> model step -> hysteresis -> scheduler -> sound.

DonkeyCar style: ``Loop(...).start(rate_hz, max_loop_count)``. Every part comes in as an
argument (source, model, preprocess, hysteresis, scheduler, sounds, sink, clock), so live use,
replay (a walk source and a :class:`~walkaid.runtime.clock.VirtualClock`) and tests (fakes)
run the same code. Ticks are scheduled on absolute times ``t0 + k / rate_hz``, so the loop
never drifts; a tick that overruns skips the ticks it missed (logged), it never queues up
stale frames. Each tick produces a :class:`TickRecord` handed to every observer (event log,
recorder, replay's report) after the sound, if any, was started.

Fail-safe: each tick finds at most one problem: no good frame for ``lost_after_s`` (none, or
bit-identical ones for ``frozen_after_s``, a source that knows it is broken, or one whose read
raised) is "camera lost". Frozen frames are judged here only, for every source, on the frames'
capture times (a :class:`~walkaid.runtime.faults.FrozenDetector`), and the source is asked to
``reopen`` when they first count as frozen and after every further ``frozen_after_s`` (a camera
lets go of the device and opens it again; a file or walk cannot). Frames that show nothing (a
covered lens, darkness, an overexposed sensor: :func:`~walkaid.runtime.faults.no_picture`) are
not inferred, so the last decision holds, and after ``frozen_after_s`` of them (at most
``NO_PICTURE_AFTER_S``) the camera is lost in the same way; a frame under ``MIN_FRAME_SIDE_PX``
(or half the model's input) a side is lost at once. An exception from preprocessing or the model,
or output that is not a probability and three energies, is "model error" (the recurrent state is
reset; the hysteresis keeps its last judgement), except that a :class:`UserError` on each of the first
``SETTING_ERROR_FRAMES`` frames, none inferred (a setting that does not fit the frames), stops the loop with
that error (until then such a frame is held, with one log line and no fault: one odd first frame from a
camera still settling is not the end of the run); a decision made more than ``max_decision_age_s`` after
its frame was captured is "too slow" (its warning would come too late to act on); a tick the :class:`Watchdog` caught hanging
is "loop stuck"; a sink whose ``problem`` is set is "sound output lost" (or "sound output slow":
its sounds keep starting late). A
:class:`~walkaid.runtime.faults.FaultDebounce` turns problems into one fault that ends after
``recover_after_s`` without a problem, so a flickering camera cannot make the aid flap, and a
brief gap (under ``lost_after_s``) resets nothing. Frames the preprocessing judged no view of the
configured fisheye (its ``view_problem``: another camera, a circle set wrong) are a "camera view"
fault beside those, until frames judged later are right. The scheduler turns the fault into the fault
sound and its end into "recovered"; a tick whose frame was inferred in time still warns of a
hazard while the fault lasts (a lost sound output, a camera view judged wrong, or a model error every
few frames, must not hide what the good frames show). The optional watchdog thread plays the fault sound while one
tick hangs (a stuck driver or model), since the loop cannot.

The scheduler runs on the ticks' scheduled times, so warnings keep the grid's rhythm: waiting
for a frame or a slow step delays a sound by that much, never the ones after it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from walkaid.errors import UserError
from walkaid.runtime.audio import AudioSink
from walkaid.runtime.clock import Clock
from walkaid.runtime.direction import pan_from_energies
from walkaid.runtime.faults import NO_PICTURE_AFTER_S, BlindDetector, FaultDebounce, FrozenDetector
from walkaid.runtime.hysteresis import Hysteresis, HysteresisSettings, Safety
from walkaid.runtime.model import TraversabilityModel
from walkaid.runtime.scheduler import SchedulerSettings, Sound, WarningScheduler
from walkaid.runtime.sounds import SoundBank
from walkaid.runtime.sources import Frame, FrameSource

log = logging.getLogger(__name__)

STAGES = ("grab", "preprocess", "infer", "decide", "audio")
MIN_FRAME_SIDE_PX = 16
SETTING_ERROR_FRAMES = 3  # frames in a row, from the first, that a setting must refuse before the run stops


@dataclass
class TickRecord:
    """What one tick saw and did. Arrays are references (no copies): copy what you keep."""

    index: int  # tick number k: scheduled at t0 + k / rate_hz
    t_s: float  # clock time of the decision (walk time under replay)
    scheduled_s: float  # when the tick was due
    state: str  # "SAFE" / "UNSAFE" after this tick
    frame_index: int | None = None  # None: no new frame this tick
    capture_time_s: float | None = None  # loop clock
    source_t_s: float | None = None  # the frame's time within its walk or video
    p: float | None = None  # traversable probability; None: no inference this tick
    held: str | None = None  # why a frame that came was not inferred: "no picture" (the last decision holds, no
    # fault yet), "frozen" (frozen, or no picture for too long), "camera" (another camera problem: too small, the
    # source lost) or "setting" (refused by a setting, none inferred yet); None: inferred (or failed), or no frame
    energies: tuple[float, float, float] | None = None  # residual (left, centre, right)
    pan: float = 0.0  # of the sound started, -1 left .. +1 right
    sound: str | None = None  # Sound value started this tick
    interrupted: str | None = None  # the sound it cut off
    fault: str | None = None  # "camera lost: ..." / "model error: ..." / "too slow: ..." / "loop stuck: ..." /
    # "sound output lost: ..." / "sound output slow: ..." / "camera view: ..."; None = fine
    skipped_ticks: int = 0  # ticks skipped just before this one (overrun)
    latency_s: float | None = None  # frame capture -> sound handed to the sink (clock time)
    timings_s: dict[str, float] = field(default_factory=dict)  # per stage, perf_counter seconds
    frame: Frame | None = None
    input_tensor: Any = None  # the preprocessed frame, (1, C, S, S) float32 in [-1, 1]
    generated: Any = None  # I' (1, C, S, S) in [-1, 1], with keep_generated=True and a model that exposes it

    @property
    def image_bgr(self) -> np.ndarray | None:
        return None if self.frame is None else self.frame.image_bgr

    def to_event(self, timings: bool = True) -> dict[str, Any]:
        """The JSON-able summary for the event log (no arrays)."""
        event: dict[str, Any] = {
            "t_s": self.t_s, "tick": self.index, "frame": self.frame_index,
            "capture_time_s": self.capture_time_s, "p": self.p, "state": self.state,
            "sound": self.sound, "pan": self.pan if self.sound else None, "fault": self.fault,
            "energies": self.energies,
        }
        if self.interrupted:
            event["interrupted"] = self.interrupted
        if self.skipped_ticks:
            event["skipped_ticks"] = self.skipped_ticks
        if timings:
            event["timings_ms"] = {k: round(v * 1000, 3) for k, v in self.timings_s.items()}
            if self.latency_s is not None:
                event["latency_ms"] = round(self.latency_s * 1000, 3)
        return event


@dataclass
class LoopSummary:
    ticks: int = 0
    skipped_ticks: int = 0
    inferences: int = 0
    model_errors: int = 0
    first_model_error: str | None = None  # the first one's fault line
    camera_lost_ticks: int = 0
    faults: int = 0  # fault episodes (each begins with one fault sound)
    sounds: Counter = field(default_factory=Counter)
    stopped_by: str = "--max-ticks reached"  # else set to why it stopped

    def nothing_inferred(self) -> str | None:
        """Why a recorded walk has nothing to score (the model failed on every frame it was given), or None."""
        if self.model_errors and not self.inferences:
            return (f"the model gave no probability for any of the {self.model_errors} frames it was given "
                    f"({self.first_model_error})")
        return None


class Watchdog:
    """Calls ``on_stall(stuck_s)`` while one tick has been running longer than ``timeout_s``:
    at once, then every ``repeat_s`` (default ``timeout_s``).

    Real time on purpose: it guards against the loop itself hanging, whatever its clock.
    """

    def __init__(self, timeout_s: float, on_stall: Callable[[float], None], repeat_s: float | None = None):
        self.timeout_s = timeout_s
        self.repeat_s = max(timeout_s, repeat_s or 0.0)
        self._on_stall = on_stall
        self._busy_since: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="walkaid-watchdog", daemon=True)
        self.stalls = 0

    def start(self) -> None:
        self._thread.start()

    def busy(self, is_busy: bool) -> None:
        self._busy_since = time.monotonic() if is_busy else None

    def _run(self) -> None:
        last_alarm, last_since = 0.0, None
        while not self._stop.wait(min(0.25, self.timeout_s / 4)):
            since = self._busy_since
            now = time.monotonic()
            if since is None or now - since <= self.timeout_s:
                continue
            if since != last_since or now - last_alarm >= self.repeat_s:  # a new hang alarms at once
                last_alarm, last_since = now, since
                self.stalls += 1
                log.error("the loop has been stuck for %.1f s", now - since)
                try:
                    self._on_stall(now - since)
                except Exception:
                    log.exception("watchdog could not play the fault sound")

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)


class Loop:
    """The live aid's loop. The caller opens and closes the source and the sink."""

    def __init__(
        self,
        *,
        source: FrameSource,
        model: TraversabilityModel,
        preprocess: Callable[[np.ndarray], Any],
        hysteresis: Hysteresis,
        scheduler: WarningScheduler,
        sounds: SoundBank,
        sink: AudioSink,
        clock: Clock,
        observers: Sequence[Callable[[TickRecord], None]] = (),
        lost_after_s: float = 1.0,
        recover_after_s: float = 2.0,
        frozen_after_s: float | None = None,
        volume: float = 0.8,
        directional_cue: bool = False,
        pan_strength: float = 1.0,
        frame_wait_s: float = 0.0,
        keep_generated: bool = False,
        watchdog_s: float | None = None,
        max_decision_age_s: float | None = None,
        min_frame_side_px: int = 0,
        lens_rects: Callable[[tuple[int, int]], Sequence[tuple[str, tuple[int, int, int, int]]]] | None = None,
        camera_rules: tuple[Any, Any] | None = None,
    ):
        self.source = source
        self.model = model
        self.preprocess = preprocess
        self.hysteresis = hysteresis
        self.scheduler = scheduler
        self.sounds = sounds
        self.sink = sink
        self.clock = clock
        self.observers = list(observers)
        self.lost_after_s = lost_after_s
        self.faults = FaultDebounce(recover_after_s)
        self._frozen = FrozenDetector(frozen_after_s) if frozen_after_s else None
        self._blind = BlindDetector(min(frozen_after_s, NO_PICTURE_AFTER_S)) if frozen_after_s else None
        if camera_rules is not None:  # (frozen, blind) detectors of another make: a recorded loop replays the verdicts
            self._frozen, self._blind = camera_rules  # of the live loop that recorded it (walkaid.replay.recorded)
        self._frozen_now = False  # the latest frame was frozen, or showed nothing for too long: not a fresh frame
        self.min_frame_side_px = min_frame_side_px
        self.lens_rects = lens_rects  # (H, W) -> [(lens, (x0, y0, w, h))] of each lens the model reads: no_picture looks there
        self.volume = volume
        self.directional_cue = directional_cue
        self.pan_strength = pan_strength
        self.frame_wait_s = frame_wait_s
        self.keep_generated = keep_generated
        self.watchdog_s = watchdog_s
        self.max_decision_age_s = max_decision_age_s
        self.summary = LoopSummary()
        self._stop = threading.Event()
        self.finished = threading.Event()  # set when start() has returned (or raised)
        self._state = None
        self._last_frame_s: float | None = None  # capture time of the latest good (not frozen) frame
        self._problem_kind: str | None = None
        self._fault_before: str | None = None  # the last tick's fault (a new episode begins when it was None)
        self._model_failing = False
        self._setting_errors = 0  # frames in a row from the first refused by a UserError, none inferred
        self._source_failing = False
        self._stuck_s: float | None = None  # set by the watchdog thread when it caught this tick hanging
        self._pan = 0.0
        self._started_s: float | None = None

    def stop(self) -> None:
        """Ask the loop to finish after the current tick, from any thread (a signal handler must
        hand it to a thread, as :mod:`walkaid.runtime.signals` does: ``Event.set`` takes a lock
        the interrupted main thread may hold)."""
        self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def start(self, rate_hz: float = 3.0, max_loop_count: int | None = None) -> LoopSummary:
        """Run until ``stop()``, the source is finished, or ``max_loop_count`` ticks."""
        if rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        period_s = 1.0 / rate_hz
        watchdog = None
        self.finished.clear()
        try:
            if self.watchdog_s:
                watchdog = Watchdog(self.watchdog_s, self._on_stall, repeat_s=self.scheduler.settings.fault_repeat_s)
                watchdog.start()
            t0 = self._started_s = self.clock.now()
            self._state = self.model.initial_state()
            k = skipped = 0
            while max_loop_count is None or self.summary.ticks < max_loop_count:
                due_s = t0 + k * period_s
                self.clock.sleep_until(due_s, self._stop)
                if self._stop.is_set():
                    self.summary.stopped_by = "stop"
                    break
                if watchdog:
                    watchdog.busy(True)
                record = self.tick(k, due_s, skipped)
                if watchdog:
                    watchdog.busy(False)
                if record is None:
                    self.summary.stopped_by = "source finished"
                    break
                k += 1
                now_s = self.clock.now()
                behind = int((now_s - t0) / period_s) + 1  # the first tick still in the future
                skipped = max(0, behind - k) if now_s > t0 + k * period_s else 0
                if skipped:
                    self.summary.skipped_ticks += skipped
                    log.warning("tick %d overran by %.0f ms: skipping %d tick(s)", k - 1, 1000 * (now_s - (t0 + k * period_s)), skipped)
                    k += skipped
        finally:
            if watchdog:
                watchdog.stop()
            self.finished.set()
        return self.summary

    def _on_stall(self, stuck_s: float) -> None:
        """The watchdog's alarm (its thread): the fault sound now, and a "loop stuck" problem for the tick."""
        self._stuck_s = stuck_s
        self.sink.play(self.sounds.render(Sound.FAULT, 0.0, self.volume), self.clock.now(), Sound.FAULT)
        self.summary.sounds[Sound.FAULT.value] += 1  # played, so counted: the stop record lists every sound

    # ------------------------------------------------------------------ one tick

    def tick(self, index: int, scheduled_s: float, skipped_ticks: int = 0) -> TickRecord | None:
        """Run one tick now and hand its record to the observers.

        Returns None, and tells no observer, when a file source has ended: that is the end of
        the walk, not a tick without a frame (a camera drop-out is one, and is reported).
        """
        perf = time.perf_counter
        timings: dict[str, float] = {}
        t = perf()
        frame, read_error = self._read(scheduled_s)
        timings["grab"] = perf() - t
        if frame is None and read_error is None and self.source.finished:
            return None
        now_s = self.clock.now()
        problem = self._camera_problem(now_s, frame, read_error)
        p = energies = x = generated = None
        held = None
        if frame is not None and problem is not None:
            held = "frozen" if self._frozen_now else "camera"
        elif frame is not None and self._blind is not None and self._blind.blind_now:
            held = "no picture"
        if frame is not None and held is None:
            p, energies, x, generated, problem = self._infer(frame, timings)  # a frame showing nothing holds the last decision
            if p is None and problem is None:
                held = "setting"  # refused by a setting before any frame was inferred (see _infer)
        problem = problem or self._slow_problem(frame if p is not None else None)
        problem = problem or getattr(self.sink, "problem", None)  # a lost or slow sound output is a fault too
        fault = self._debounced(now_s, problem)
        # A view judged wrong is a fault of its own, beside the debounced problems (it must neither end a camera loss's
        # recovery nor make each drop-out a new loss): it lasts until frames judged later are right.
        fault = fault or getattr(self.preprocess, "view_problem", None)
        if fault is not None and self._fault_before is None:
            self.summary.faults += 1
        self._fault_before = fault

        t = perf()
        if p is not None:
            safety = self.hysteresis.update(p, frame.capture_time_s)
        else:
            safety = self.hysteresis.state
        if self.directional_cue and energies is not None:
            self._pan = pan_from_energies(energies, self.pan_strength)
        cue = self.scheduler.update(
            scheduled_s, hazard=safety is Safety.UNSAFE, fault=fault is not None, inference_ok=p is not None,
            pan=self._pan, decision_fresh=problem is None or problem.startswith("sound output"),
            warning_pending=self.hysteresis.warning_pending,  # good news must not come just before a warning
        )
        timings["decide"] = perf() - t

        t = perf()
        latency_s = None
        if cue is not None:
            self.sink.play(self.sounds.render(cue.sound, cue.pan, self.volume), now_s, cue.sound)
            self.summary.sounds[cue.sound.value] += 1
            if frame is not None:
                latency_s = self.clock.now() - frame.capture_time_s
        timings["audio"] = perf() - t
        look_due = getattr(self.preprocess, "look_due", None)
        if look_due is not None:  # the camera-view check looks at this tick's frame after its sound: it never delays one
            t = perf()
            look_due()
            timings["view"] = perf() - t

        record = TickRecord(
            index=index, t_s=now_s, scheduled_s=scheduled_s, state=safety.value,
            frame_index=None if frame is None else frame.index,
            capture_time_s=None if frame is None else frame.capture_time_s,
            source_t_s=None if frame is None else frame.source_t_s,
            p=p, held=held, energies=energies, pan=cue.pan if cue else 0.0,
            sound=cue.sound.value if cue else None,
            interrupted=cue.interrupts.value if cue and cue.interrupts else None,
            fault=fault, skipped_ticks=skipped_ticks, latency_s=latency_s, timings_s=timings,
            frame=frame, input_tensor=x, generated=generated,
        )
        self.summary.ticks += 1
        for observer in self.observers:
            try:
                observer(record)
            except Exception:  # a broken log or recorder must not silence the warnings
                log.exception("observer %r failed", observer)
        return record

    def _read(self, scheduled_s: float) -> tuple[Frame | None, str | None]:
        """The source's frame, or (None, why) when its read raised: a broken camera is a lost camera, not a crash."""
        try:
            frame = self.source.read(not_before_s=scheduled_s, timeout_s=self.frame_wait_s)
        except UserError:  # a file that cannot be read on: the run ends with one line (and the fault sound)
            raise
        except Exception as exc:
            if not self._source_failing:
                log.exception("%s: read failed", getattr(self.source, "name", "the source"))
            self._source_failing = True
            return None, f"read failed: {type(exc).__name__}: {str(exc)[:120]}"
        self._source_failing = False
        return frame, None

    def _slow_problem(self, decided: Frame | None) -> str | None:
        """"loop stuck" when the watchdog caught this tick hanging; "too slow" when the decision on
        ``decided`` (the frame inferred this tick) came over ``max_decision_age_s`` after its capture."""
        stuck_s, self._stuck_s = self._stuck_s, None
        if stuck_s is not None:
            return f"loop stuck: one step took over {stuck_s:.1f} s"
        if decided is None or self.max_decision_age_s is None:
            return None
        age_s = self.clock.now() - decided.capture_time_s
        if age_s > self.max_decision_age_s:
            return (f"too slow: the decision came {age_s:.1f} s after its frame (more than rate.max_decision_age_s "
                    f"{self.max_decision_age_s:g} s)")
        return None

    def _reopen(self, problem: str) -> None:
        """Ask the source to reopen (a camera lets go of the device and opens it again; a file cannot). A source
        without ``reopen``, or one that raises, stays as it is: the frames stay frozen, a fault, never a stop."""
        try:
            getattr(self.source, "reopen", lambda problem: None)(problem)
        except Exception:
            log.exception("%s: reopening after %s failed", self.source.name, problem)

    def _camera_problem(self, now_s: float, frame: Frame | None, read_error: str | None = None) -> str | None:
        frozen = None
        if frame is not None:
            shape = np.shape(frame.image_bgr)
            if len(shape) >= 2 and min(shape[:2]) < self.min_frame_side_px:
                read_error = (f"a {shape[1]}x{shape[0]} px frame, too small to show anything (at least "
                              f"{self.min_frame_side_px} px a side)")
            stuck, reopen_stuck = self._frozen.update(frame.image_bgr, frame.capture_time_s) if self._frozen else (None, False)
            blind, reopen_blind = self._blind.update(self._lens_images(frame.image_bgr), frame.capture_time_s) if self._blind else (None, False)
            frozen = stuck or blind
            self._frozen_now = frozen is not None
            reopen = reopen_stuck if stuck else reopen_blind  # the detector that spoke says when to reopen
            if frozen is None:
                self._last_frame_s = frame.capture_time_s
            elif reopen:
                self._reopen(frozen)
        since_s = self._last_frame_s if self._last_frame_s is not None else self._started_s
        silent_s = now_s - since_s if since_s is not None else 0.0
        # Hysteresis on the gap: lost after lost_after_s without a good frame, but back only
        # while good frames come at least every lost_after_s / 2, so a camera hovering near
        # the limit (about 1 frame/s) stays one fault instead of flapping.
        recovering = (self.faults.fault or "").startswith("camera lost")
        limit_s = self.lost_after_s / 2 if recovering else self.lost_after_s
        if read_error is not None:
            problem = read_error
        elif self.source.lost:
            problem = self.source.problem or "the source reports it is broken"
        elif frozen is not None:
            problem = frozen
        elif silent_s > limit_s:
            why = self.source.problem
            problem = f"no new frame for {silent_s:.1f} s" + (f" ({why})" if why else "")
        else:
            return None
        self.summary.camera_lost_ticks += 1
        return f"camera lost: {problem}"

    def _lens_images(self, image: np.ndarray) -> list[tuple[str, np.ndarray]]:
        """(lens, image) of the parts of the frame the model reads (one lens of a side-by-side dual fisheye,
        or both of a stereo pair)."""
        if self.lens_rects is None or np.ndim(image) < 2:
            return [("single", image)]
        return [(lens, image[y0 : y0 + h, x0 : x0 + w]) for lens, (x0, y0, w, h) in self.lens_rects(image.shape[:2])]

    def _debounced(self, now_s: float, problem: str | None) -> str | None:
        """The fault this tick: starts with a problem, ends ``recover_after_s`` after the last one."""
        kind = problem.split(":")[0] if problem else None
        if kind != self._problem_kind:
            if kind is not None:
                log.error("%s", problem)
            elif self.faults.fault is not None:
                log.info("%s: no longer (the fault clears after %.1f s without a problem)", self._problem_kind, self.faults.needed_clear_s)
            self._problem_kind = kind
        was = self.faults.fault
        fault, _ = self.faults.update(now_s, problem)
        if kind == "camera lost" and not (was or "").startswith("camera lost"):
            self.hysteresis.reset()  # a new loss: what it knew is stale; start afresh when frames return
            self._state = self._fresh_state()
        if was is not None and fault is None:  # a camera-view fault is not debounced: it may go on
            goes_on = " (the camera-view fault goes on)" if getattr(self.preprocess, "view_problem", None) else ""
            log.info("fault cleared: %s%s", was, goes_on)
        return fault

    def _infer(self, frame: Frame, timings: dict[str, float]):
        perf = time.perf_counter
        t = perf()
        x = generated = None
        try:
            x = self.preprocess(frame.image_bgr)
            timings["preprocess"] = perf() - t
            t = perf()
            p, self._state, energies = self.model.step(x, self._state)
            timings["infer"] = perf() - t
            p = float(p)
            if not 0.0 <= p <= 1.0:  # also catches NaN
                raise ValueError(f"p = {p} is not a probability")
            energies = tuple(float(e) for e in energies)
            if len(energies) != 3:
                raise ValueError(f"{len(energies)} residual energies, not 3 (left, centre, right)")
        except Exception as exc:
            timings.setdefault("preprocess", perf() - t)
            timings.setdefault("infer", perf() - t)
            self._setting_errors = self._setting_errors + 1 if isinstance(exc, UserError) else 0
            if not self.summary.inferences and self._setting_errors:
                # a setting that does not fit the frames (a fisheye centre outside the picture, a stereo model's
                # pair on a mono camera) before any frame was inferred: refused, not a fault it would play forever;
                # until SETTING_ERROR_FRAMES frames refused it, the frame is held (a camera still settling), one line
                if self._setting_errors >= SETTING_ERROR_FRAMES:
                    raise UserError(f"frame {frame.index}: {exc}") from exc
                log.warning("frame %d not inferred: %s (the run stops if the first %d frames all refuse it)",
                            frame.index, exc, SETTING_ERROR_FRAMES)
                self.summary.model_errors += 1
                self.summary.first_model_error = self.summary.first_model_error or f"model error: UserError: {str(exc)[:120]}"
                return None, None, x, None, None
            self.summary.model_errors += 1
            if not self._model_failing:
                log.exception("model error on frame %d", frame.index)
            self._model_failing = True
            # The recurrent state may be what broke: start it afresh. The hysteresis keeps its last
            # judgement (resetting it to SAFE let an error every third frame hide a wall for good),
            # and an all-clear needs its whole dwell of good frames after the error.
            self.hysteresis.hold()
            self._state = self._fresh_state()
            problem = f"model error: {type(exc).__name__}: {str(exc)[:120]}"
            self.summary.first_model_error = self.summary.first_model_error or problem
            return None, None, x, None, problem
        if self._model_failing:
            log.info("model works again")
        self._model_failing = False
        self.summary.inferences += 1
        if self.keep_generated:
            generated = getattr(self.model, "last_generated", None)
        return p, energies, x, generated, None

    def _fresh_state(self):
        try:
            return self.model.initial_state()
        except Exception:
            log.exception("model initial_state failed")
            return self._state


# ---------------------------------------------------------------------- assembly


FAILED_TRIES = 3  # a camera-view check that raised this many tries in a row keeps no fault of frames of another size


class FramePreprocess:
    """frame BGR -> torch (1, C, S, S) float32 in [-1, 1], via ``walkaid.data.fisheye.Preprocessor``, and a
    verdict on the camera's view.

    ``view`` is the model's (its file's ``preprocessing.view``): the part of the fisheye it was
    trained on; None is the whole lens.

    The preprocessor's remap maps are built for the first frame's shape and rebuilt if the
    shape changes (a camera reopened at another resolution). The first :data:`SURROUND_FRAMES`
    frames of each shape are judged (:mod:`walkaid.data.view_check`: lit outside the configured
    circle, a circle of their own far from it, most of the model's view outside the frame); after
    that one frame in :data:`~walkaid.data.view_check.LOOK_EVERY_FRAMES` is looked at and the view
    judged again on the last five looked at (a camera put right, or swapped, at the same size: three
    to five looks to turn a verdict). A frame is looked at in :meth:`look_due`, which the loop calls
    after the tick's sound, so the check (about 10 ms a 1920x960 frame) never delays a warning.

    A verdict of another kind than the last at that shape is logged and given to ``on_view_warning``
    (the event log; words None: the view is right again), but not the verdict last told of a frame
    size while the fault has held, found again (frames of two sizes taking turns, a stray frame).
    One the aid is not to be relied on with is
    held in :attr:`view_problem`, which the loop makes a fault the wearer hears, until a later verdict
    finds the view right (the last verdict holds while frames are judged, and when a later one is
    not conclusive: a dark scene shows no lens edge; at a new shape too, where a warning of those
    frames, such as a view mostly off them, is told all the same, the fault still on, unless that
    shape was told of already). A check that raises is
    logged once a shape and tried again one frame in :data:`~walkaid.data.view_check.LOOK_EVERY_FRAMES`;
    frames of a new shape on which it raised :data:`FAILED_TRIES` times before any verdict keep no fault
    of the last shape (one judged not conclusive there keeps it: the safe side).
    """

    def __init__(self, fisheye_config, input_size: int, layout: str = "mono", view: dict | None = None,
                 on_view_warning: Callable[[str | None, bool], None] | None = None):
        from walkaid.data.fisheye import SURROUND_FRAMES, View

        self.fisheye_config = fisheye_config
        self.input_size = input_size
        self.layout = layout
        self.view = View.from_meta(view)
        self.on_view_warning = on_view_warning
        self.view_problem: str | None = None  # "camera view: ..." while frames judged no view of the fisheye come
        self._shape: tuple[int, int] | None = None
        self._pre = None
        self._looks: deque = deque(maxlen=SURROUND_FRAMES)  # view_check.Look of the latest frames looked at
        self._since_look = 0  # frames since the last one due a look
        self._due: np.ndarray | None = None  # the frame look_due looks at
        self._said: tuple[str | None, bool] | None = None  # this shape's last verdict: its kind, fault
        self._failures = 0  # the check's tries that raised, in a row, at this shape (the first logged)
        self._failure_logged = False
        self._fault_shape: tuple[int, int] | None = None  # the frame shape view_problem was judged on
        self._told: dict[tuple[int, int], str] = {}  # frame shape -> the kind last told of it while view_problem has held

    def __call__(self, frame_bgr: np.ndarray):
        import torch

        from walkaid.data.fisheye import Preprocessor
        from walkaid.data.view_check import LOOK_EVERY_FRAMES

        shape = frame_bgr.shape[:2]
        pre = self._pre if shape == self._shape else Preprocessor(self.fisheye_config, shape, self.input_size,
                                                                   layout=self.layout, view=self.view)
        x = torch.from_numpy(pre.to_tensor_input(frame_bgr))[None]  # a frame it refuses (16-bit, grey) is named there
        if shape != self._shape:  # a new shape, once a frame of it is read: judged afresh
            self._pre, self._shape, self._said, self._due = pre, shape, None, None
            self._failures, self._failure_logged = 0, False
            self._looks.clear()
        self._since_look += 1
        if (self._said is None and not self._failures) or self._since_look >= LOOK_EVERY_FRAMES:
            self._since_look = 0  # every frame until the first verdict, then one in LOOK_EVERY_FRAMES
            self._due = frame_bgr
        return x

    def look_due(self) -> None:
        """Look at the frame due a look, if one is, and judge the view when five are in. Never raises: a check
        that breaks must not fail the frame it checks, nor the tick."""
        from walkaid.data.view_check import look

        frame_bgr, self._due = self._due, None
        if frame_bgr is None:
            return
        try:
            self._looks.append(look(frame_bgr, self.fisheye_config, self.layout))
            if len(self._looks) == self._looks.maxlen:
                self._judge()
        except Exception:
            self._check_failed()
        else:
            self._failures = 0

    def judge_what_came(self) -> None:
        """Judge the view on the frames of the latest shape looked at so far, if none of that shape was judged
        yet: where the input ended before :data:`SURROUND_FRAMES` of them (a replay of a few photos: too
        late for a fault). Never raises."""
        if self._said is None and self._looks:
            try:
                self._judge()
            except Exception:
                self._check_failed()

    def _check_failed(self) -> None:
        from walkaid.data.view_check import LOOK_EVERY_FRAMES

        width, height = self._shape[1], self._shape[0]
        if not self._failure_logged:
            log.exception("frames %dx%d: the camera-view check failed (tried again one frame in %d)", width, height,
                          LOOK_EVERY_FRAMES)
        self._failures += 1
        self._failure_logged = True
        if self._said is None and self.view_problem is not None and self._failures >= FAILED_TRIES:
            # a fault judged on frames of another size, and these cannot be judged: it ends, and is told to end
            words = f"frames {width}x{height}: these frames cannot be judged ({self._failures} checks in a row raised)"
            log.warning("%s: the camera-view fault ends", words)
            self.view_problem, self._said, self._fault_shape, self._told = None, ("unjudged", False), None, {}
            if self.on_view_warning is not None:
                self.on_view_warning(words, False)

    def _judge(self) -> None:
        from walkaid.data.view_check import verdict

        width, height = self._shape[1], self._shape[0]
        said = verdict(list(self._looks), self._pre.off_frame_share, self.fisheye_config, self.layout, self._shape)
        words = f"frames {width}x{height}: {said.words}" if said.words else None
        if not said.conclusive and self.view_problem is not None:  # no sign either way (a dark scene): the fault holds,
            self._said = self._said or ("held", True)  # even one judged on frames of another size
            if words and self._shape not in self._told:  # a warning of frames nothing was told of yet is told
                self._told[self._shape] = said.kind
                log.warning("%s (the camera-view fault of frames %dx%d goes on)", words, *self._fault_shape[::-1])
                if self.on_view_warning is not None:
                    self.on_view_warning(words, True)
            return
        if self._said is not None and not said.conclusive:
            return  # the last verdict holds
        before, self._said = self._said, (said.kind, said.fault)
        if self._said == before:
            return  # the same verdict, its measures varied: not told again
        if said.fault and self.view_problem is not None and self._told.get(self._shape) == said.kind:
            # the fault held, found again on frames it was last told of, after frames of another size came between
            self.view_problem, self._fault_shape = f"camera view: {words}", self._shape
            return
        held = self.view_problem is not None
        fault_ended = held and not said.fault
        self.view_problem = f"camera view: {words}" if said.fault else None
        self._fault_shape = self._shape if said.fault else None
        self._told = {**(self._told if held else {}), self._shape: said.kind} if said.fault else {}
        if fault_ended:
            log.info("frames %dx%d: the camera-view fault ends%s", width, height, "" if words else ": a view of the configured fisheye")
        elif before is not None and before[0] and not words:
            log.info("frames %dx%d: a view of the configured fisheye again", width, height)
        if words:  # a fault is logged as the loop's other faults are; a warning as a warning
            (log.error if said.fault else log.warning)("%s", f"camera view: {words}" if said.fault else words)
        if self.on_view_warning is not None and (words or before is not None or fault_ended):
            self.on_view_warning(words, said.fault)


def make_preprocess(fisheye_config, input_size: int, layout: str = "mono", view: dict | None = None,
                    on_view_warning: Callable[[str | None, bool], None] | None = None) -> FramePreprocess:
    """The live loop's preprocessing (:class:`FramePreprocess`)."""
    return FramePreprocess(fisheye_config, input_size, layout, view, on_view_warning)


def build_loop_parts(
    config,
    *,
    model: TraversabilityModel | None = None,
    model_path: str | None = None,
    sink: AudioSink | None = None,
    clock: Clock | None = None,
    preprocess: Callable[[np.ndarray], Any] | None = None,
    sounds: SoundBank | None = None,
    on_view_warning: Callable[[str | None, bool], None] | None = None,
) -> dict[str, Any]:
    """Everything but the source, clock and observers, from a :class:`WalkaidConfig`.

    ``Loop(source=..., clock=..., observers=[...], **build_loop_parts(config, ...))``. The model
    is loaded from ``model_path`` (default ``config.model.path``) unless one is given; the sink
    is the config's fallback chain unless one is given; the sounds are read from the config's
    folder unless already read (``sounds``: the bank ``walkaid run`` announces its faults with).
    ``on_view_warning`` hears it (words, and whether a fault) when the camera's frames are judged no view of the
    configured fisheye, and (None, False) when a later verdict finds it right (a verdict of the same kind as the
    last is not told again).
    """
    from walkaid.data.fisheye import frame_layout, lens_rect, model_lenses
    from walkaid.runtime.guard import open_sink
    from walkaid.runtime.model import load_model

    if model is None:
        model = load_model(model_path or config.model.path, threads=config.model.threads)
    layout = frame_layout(getattr(model, "channels", 3))  # the frame holds a stereo model's pair side by side
    if preprocess is None:
        from walkaid.data.fisheye import check_model_preprocessing

        info = getattr(model, "info", None)
        check_model_preprocessing(getattr(info, "metadata", {}).get("preprocessing"), config.fisheye,
                                  getattr(model, "path", "the model"))
        preprocess = make_preprocess(config.fisheye, model.input_size, layout, view=getattr(info, "view", None),
                                     on_view_warning=on_view_warning)
    lenses = model_lenses(config.fisheye.lens, layout)
    sounds = sounds if sounds is not None else SoundBank(config.audio.sample_rate_hz, config.audio.sounds_dir)
    if sink is None:
        sink = open_sink(config.audio, origin_s=clock.now() if clock is not None else None)
    return {
        "model": model,
        "preprocess": preprocess,
        "hysteresis": Hysteresis(HysteresisSettings.from_config(config.hysteresis)),
        "scheduler": WarningScheduler(SchedulerSettings.from_config(config.audio), sounds.durations_s),
        "sounds": sounds,
        "sink": sink,
        "max_decision_age_s": config.rate.max_decision_age_s,
        "lost_after_s": config.camera.lost_after_s,
        "recover_after_s": config.camera.recover_after_s,
        "frozen_after_s": config.camera.frozen_after_s,
        # Smaller frames hold nothing the model could read, whatever they are upscaled to.
        "min_frame_side_px": max(MIN_FRAME_SIDE_PX, getattr(model, "input_size", 0) // 2),
        "lens_rects": lambda shape: [(lens, lens_rect(lens, shape)) for lens in lenses],
        "volume": config.audio.volume,
        "directional_cue": config.audio.directional_cue,
        "pan_strength": config.audio.pan_strength,
    }
