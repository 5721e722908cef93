"""``walkaid bench live``: latency, CPU and memory of the live loop, and drift over an hour.

Real time, with a synthetic camera (a :class:`~walkaid.runtime.camera.CameraSource` over a
fake capture that delivers pre-made frames at ``camera.fps`` and resolution, so decoding
costs nothing: a real camera adds its driver's and JPEG decoder's cost), the configured
model (found as ``walkaid run`` finds it, from any folder; a missing one is refused rather
than silently replaced) and the configured audio chain (the recording backend when no
audible output opens, said in the report). To measure capture-to-sound latency on
every other tick, the model's p is overridden to alternate hazard / clear, with zero dwell
and zero cooldown, so each hazard onset starts a sound in the tick that saw it. A sound's start
is when the output backend took it (its ``play`` returned; for a sounddevice stream, when the
callback picked it up), timed on the audio worker thread: the hand-off from the loop and the
backend's own call are inside the figure, the device's output latency (printed beside it,
where the backend reports one) is not. The loop runs as ``walkaid run`` runs it: the model's
view, the event log and the watchdog.

Targets (docs): capture-to-sound-start <= 50 ms p99 (dwell not counted), CPU <= 5% of one
core at 3 Hz, RSS <= 300 MiB, no drift over a simulated hour.
"""

from __future__ import annotations

import logging
import random
import resource
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from walkaid.config import SENSITIVITY_PRESETS

log = logging.getLogger(__name__)


def synthetic_frames(width_px: int, height_px: int, count: int, seed: int = 0, fisheye=None, layout: str = "mono") -> list[np.ndarray]:
    """Test-card frames: a diagonal ramp under noise, so that they show something at any size (noise
    alone averages to a uniform grey, which the loop takes for a covered lens: ``faults.no_picture``);
    with ``fisheye`` (a FisheyeConfig), black outside its circle, as that fisheye shows a scene."""
    from walkaid.data.fisheye import fisheye_view

    rng = np.random.default_rng(seed)
    # built in uint8 (ramp <= 150, noise < 100): in int64 and float64 the temporaries of a 1920 x 960
    # frame came to about 150 MiB, which the allocator kept, and the bench reported them as the loop's RSS
    x = np.linspace(0.0, 75.0, width_px, dtype=np.float32)
    y = np.linspace(0.0, 75.0, height_px, dtype=np.float32)
    ramp = (y[:, None] + x[None, :]).astype(np.uint8)[..., None]
    frames = []
    for _ in range(count):
        frame = rng.integers(0, 100, (height_px, width_px, 3), dtype=np.uint8)
        frame += ramp
        frames.append(fisheye_view(frame, fisheye, layout) if fisheye is not None else frame)
    return frames


class SyntheticCapture:
    """A fake ``cv2.VideoCapture``: ``grab`` paces at ``fps``; frames differ (not frozen)."""

    def __init__(self, width_px: int, height_px: int, fps: float, seed: int = 0, fisheye=None, layout: str = "mono"):
        self._frames = synthetic_frames(width_px, height_px, 2, seed, fisheye, layout)
        self._period_s = 1.0 / fps
        self._next_s = time.monotonic()
        self._i = 0

    def isOpened(self) -> bool:
        return True

    def grab(self) -> bool:
        self._next_s += self._period_s
        delay = self._next_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        self._i += 1
        return True

    def retrieve(self):
        return True, self._frames[self._i % len(self._frames)]

    def release(self) -> None:
        pass


class AlternatingProbability:
    """Wraps a model: runs it, then reports p alternating low / high (a hazard every other tick).
    Its file's metadata goes with it, so the loop cuts the model's view, as ``walkaid run`` does."""

    def __init__(self, model):
        self.model = model
        self.input_size, self.channels = model.input_size, model.channels
        self.info, self.path = getattr(model, "info", None), getattr(model, "path", "the model")
        self._n = 0

    def initial_state(self):
        return self.model.initial_state()

    def step(self, x, state):
        _, state, energies = self.model.step(x, state)
        self._n += 1
        return (0.05 if self._n % 2 else 0.95), state, energies


PICKUP_WAIT_S = 0.2  # the longest a stream's callback may take to pick a sound up (blocks are ~12 ms)


class StartTimes:
    """Wraps an output backend: when each sound started, by the loop time it was asked for at (``at_s``).

    Started means the backend took it: its ``play`` returned, or for a stream that plays from a
    callback (``last_pickup_monotonic_s``), the callback's pick-up. Runs on the audio worker thread.
    """

    def __init__(self, sink, started_s: dict[float, float]):
        self.sink, self.started_s = sink, started_s

    def play(self, samples, at_s: float, sound=None) -> None:
        before = getattr(self.sink, "last_pickup_monotonic_s", None)
        self.sink.play(samples, at_s)
        started = time.monotonic()
        if hasattr(self.sink, "last_pickup_monotonic_s"):
            deadline = started + PICKUP_WAIT_S
            while self.sink.last_pickup_monotonic_s == before and time.monotonic() < deadline:
                time.sleep(0.0005)
            if self.sink.last_pickup_monotonic_s != before:
                started = self.sink.last_pickup_monotonic_s
        self.started_s[at_s] = started

    def __getattr__(self, name: str):  # name, check, close, output_latency_s: the backend's own
        return getattr(self.sink, name)


def percentiles_ms(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    a = np.asarray(values) * 1000
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max()), "n": len(a)}


def rss_mib() -> tuple[float, float]:
    current = peak = float("nan")
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                current = int(line.split()[1]) / 1024
            elif line.startswith("VmHWM:"):
                peak = int(line.split()[1]) / 1024
    except OSError:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return current, peak


def simulated_drift(rate_hz: float = 3.0, hours: float = 1.0, seed: int = 0) -> dict[str, float]:
    """Run the loop for ``hours`` on a virtual clock with random per-tick work; report drift."""
    from walkaid.config import SENSITIVITY_PRESETS
    from walkaid.runtime.audio import NullSink
    from walkaid.runtime.clock import VirtualClock
    from walkaid.runtime.hysteresis import Hysteresis, HysteresisSettings
    from walkaid.runtime.loop import Loop
    from walkaid.runtime.scheduler import SchedulerSettings, WarningScheduler
    from walkaid.runtime.sounds import SoundBank
    from walkaid.runtime.sources import PacedSource, TimedImage

    clock = VirtualClock(1000.0)
    rng = random.Random(seed)
    period_s = 1.0 / rate_hz
    n = int(hours * 3600 * rate_hz)
    image = np.zeros((8, 8, 3), np.uint8)

    class BusyModel:  # work takes 0..90% of a period
        input_size, channels = 8, 3

        def initial_state(self):
            return None

        def step(self, x, state):
            clock.advance(rng.uniform(0, 0.9 * period_s))
            return 0.9, state, (0.0, 0.0, 0.0)

    sounds = SoundBank()
    source = PacedSource("synthetic", lambda: (TimedImage(i, i * period_s, image) for i in range(n)), clock)
    source.open()
    last: dict[str, Any] = {}
    loop = Loop(source=source, model=BusyModel(), preprocess=lambda f: f, clock=clock,
                hysteresis=Hysteresis(HysteresisSettings(**SENSITIVITY_PRESETS["standard"])),
                scheduler=WarningScheduler(SchedulerSettings(), sounds.durations_s), sounds=sounds, sink=NullSink(),
                observers=[lambda r: last.update(index=r.index, t_s=r.t_s, frame=r.frame_index)])
    t0 = clock.now()
    summary = loop.start(rate_hz, n)
    return {
        "ticks": summary.ticks, "skipped_ticks": summary.skipped_ticks, "due_ticks": n,
        # when the hour's last tick ran against when it was due from the start: sleeps that each
        # added their error (a loop sleeping a period after each tick's work) would be minutes off
        "last_tick_error_s": last["t_s"] - (t0 + last["index"] * period_s),
        "frames_used": last["frame"] + 1 if last.get("frame") is not None else 0,
    }


def run_bench(config, seconds: float = 20.0) -> dict[str, Any]:
    """Run the real-time benchmark; returns the figures (see :func:`format_report`)."""
    from walkaid.config import SENSITIVITY_PRESETS
    from walkaid.errors import UserError
    from walkaid.runtime.audio import AudioError
    from walkaid.data.fisheye import SURROUND_FRAMES, frame_layout
    from walkaid.runtime.camera import CameraSource
    from walkaid.runtime.clock import SystemClock
    from walkaid.runtime.events import EventLog, EventLogger
    from walkaid.runtime.guard import open_sink
    from walkaid.runtime.live import frame_wait_s
    from walkaid.runtime.loop import Loop, build_loop_parts
    from walkaid.runtime.model import load_model, resolve_model_path

    config = config.model_copy(deep=True)
    standard = SENSITIVITY_PRESETS["standard"]  # the thresholds only need to lie between the alternating p's
    config.hysteresis.t_enter, config.hysteresis.t_exit = standard["t_enter"], standard["t_exit"]
    config.hysteresis.dwell_enter_s = config.hysteresis.dwell_exit_s = 0.0
    config.audio.cooldown_s = 0.0
    model_path = resolve_model_path(config.model.path)
    if not model_path.exists():
        raise UserError(f"model.path {config.model.path}: no such model file, here or among the shipped models "
                        "(--model FILE; `walkaid export` makes one)")
    tmp = tempfile.TemporaryDirectory(prefix="walkaid-bench-")
    config.audio.recording_path = str(Path(tmp.name) / "bench.wav")
    model = load_model(model_path, threads=config.model.threads)
    clock = SystemClock()
    cam = config.camera
    source = CameraSource("synthetic", clock, width_px=cam.width_px, height_px=cam.height_px, fps=cam.fps,
                          opener=lambda d, w, h, f: SyntheticCapture(w, h, f, fisheye=config.fisheye, layout=frame_layout(model.channels)))
    source.open()
    started_s: dict[float, float] = {}  # loop time a sound was asked for at -> monotonic time it started
    backends: list[StartTimes] = []

    def timed(backend):
        backends.append(StartTimes(backend, started_s))
        return backends[-1]

    try:
        sink = open_sink(config.audio, origin_s=clock.now(), wrap_backend=timed)
    except AudioError as exc:  # measuring needs no speaker: record instead, and say so
        log.warning("%s: measuring with the recording backend", exc)
        config.audio.backend = "recording"
        sink = open_sink(config.audio, origin_s=clock.now(), wrap_backend=timed)
    event_log = EventLog(Path(tmp.name) / "events.jsonl", config.logging.max_bytes, config.logging.backups, background=True)
    records: list = []

    def observe(r) -> None:
        records.append({"asked_s": r.t_s if r.sound else None, "capture_s": r.capture_time_s, "queued_s": r.latency_s,
                        "timings": dict(r.timings_s), "late_s": r.t_s - r.scheduled_s - r.timings_s.get("grab", 0.0)})

    parts = build_loop_parts(config, model=AlternatingProbability(model), sink=sink, clock=clock)
    loop = Loop(source=source, clock=clock, frame_wait_s=frame_wait_s(source, config.rate.inference_hz),
                watchdog_s=config.rate.watchdog_s, observers=[EventLogger(event_log), observe], **parts)
    ticks = max(3, int(seconds * config.rate.inference_hz))
    warmup = max(3, SURROUND_FRAMES)  # first ticks build remap maps, check the camera's view, warm caches; never counted
    try:
        loop.start(config.rate.inference_hz, warmup)
        usage0 = resource.getrusage(resource.RUSAGE_SELF)
        loop.summary.ticks = loop.summary.skipped_ticks = 0
        loop.start(config.rate.inference_hz, ticks)
        usage1 = resource.getrusage(resource.RUSAGE_SELF)
    finally:
        source.close()
        sink.close(clock.now())  # waits for the audio worker: every start time is in
        event_log.close()
    measured = records[warmup:]
    if not any("infer" in r["timings"] for r in measured):
        raise UserError("bench live: no measured tick ran the model (each was a fault: see the log above); "
                        "its figures would time a loop that judges nothing")
    cpu_s = (usage1.ru_utime - usage0.ru_utime) + (usage1.ru_stime - usage0.ru_stime)
    rss, peak = rss_mib()
    stage = {name: percentiles_ms([r["timings"][name] for r in measured if name in r["timings"]])
             for name in ("grab", "preprocess", "infer", "decide", "audio", "view")}  # view: the camera-view look, after the sound
    asked = [r for r in measured if r["asked_s"] is not None and r["capture_s"] is not None]
    output_latency_s = next((b.output_latency_s for b in backends if hasattr(b.sink, "output_latency_s")), None)
    period_s = 1.0 / config.rate.inference_hz
    result = {
        "seconds": ticks * period_s, "ticks": len(measured), "rate_hz": config.rate.inference_hz,
        "camera": f"synthetic {cam.width_px}x{cam.height_px} @ {cam.fps:g} fps",
        "model": str(model_path),
        "audio": sink.name, "output_latency_ms": None if output_latency_s is None else 1000 * output_latency_s,
        "latency_ms": percentiles_ms([started_s[r["asked_s"]] - r["capture_s"] for r in asked if r["asked_s"] in started_s]),
        "sounds_asked": len(asked), "sounds_not_started": sum(r["asked_s"] not in started_s for r in asked),
        "queued_latency_ms": percentiles_ms([r["queued_s"] for r in asked if r["queued_s"] is not None]),
        "tick_lateness_ms": percentiles_ms([r["late_s"] for r in measured]),
        # the CPU the measured ticks took, over the time they stand for (ticks x period)
        "stages_ms": stage, "cpu_percent_of_one_core": 100 * cpu_s / (ticks * period_s),
        "rss_mib": rss, "peak_rss_mib": peak, "skipped_ticks": loop.summary.skipped_ticks,
        "drift": simulated_drift(config.rate.inference_hz),
    }
    tmp.cleanup()
    return result


def format_report(r: dict[str, Any]) -> str:
    def pct(d):
        return f"p50 {d['p50']:.2f}  p99 {d['p99']:.2f}  max {d['max']:.2f} ms (n={d['n']})" if d else "n/a"

    lines = [
        f"walkaid bench live: {r['ticks']} ticks in {r['seconds']:.1f} s at {r['rate_hz']:g} Hz",
        f"  camera  {r['camera']}",
        f"  model   {r['model']}",
        f"  audio   {r['audio']} ("
        + ("the backend reports no output latency" if r["output_latency_ms"] is None else
           f"device output latency {r['output_latency_ms']:.1f} ms, not included below") + ")",
        f"  capture -> sound start  {pct(r['latency_ms'])}   [target p99 <= 50 ms]",
        f"  capture -> sound queued {pct(r['queued_latency_ms'])}   (handed to the audio worker)",
        f"  tick lateness           {pct(r['tick_lateness_ms'])}   (start after due, not counting the wait for a fresh frame)",
    ]
    if r["sounds_not_started"]:
        lines.append(f"  {r['sounds_not_started']} of {r['sounds_asked']} sounds asked for never started (dropped as stale or late)")
    for name, d in r["stages_ms"].items():
        lines.append(f"    {name:<11} {pct(d)}" + ("   (the camera-view check, after the tick's sound)" if name == "view" else ""))
    drift = r["drift"]
    lines += [
        f"  CPU     {r['cpu_percent_of_one_core']:.2f}% of one core   [target <= 5%]",
        f"  RSS     {r['rss_mib']:.0f} MiB (peak {r['peak_rss_mib']:.0f} MiB)   [target <= 300 MiB]",
        f"  skipped ticks {r['skipped_ticks']}",
        f"  simulated hour (virtual clock, random work 0-90% of a period): {drift['ticks']} of {drift['due_ticks']} ticks "
        f"ran, {drift['skipped_ticks']} skipped, the last one {drift['last_tick_error_s']:.2e} s after its due time   "
        "[target: no drift]",
    ]
    return "\n".join(lines)
