"""``walkaid bench soak --minutes M``: the live loop for a long time against faults, measured.

Real time, the configured model and the whole live assembly (the guarded sink, the event log,
a :class:`~walkaid.runtime.camera.CameraSource`), but two fake devices that misbehave on a
schedule:

- :class:`FlickeringCapture`: a camera at ``camera.fps`` whose frames differ (sensor noise)
  but which drops out: a short gap (under ``camera.lost_after_s``) every ``FLICKER_EVERY_S``,
  and a long one (over it) every ``DROPOUT_EVERY_S``, where it fails its reads as an
  unplugged camera does, so the source reconnects;
- :class:`StallingDevice`: a sound output that stops taking samples twice (its calls block for
  ``STALL_S``, like a stalled ALSA device), at one third and two thirds of the run.

It prints whether the ticks stayed on time, how much the resident memory grew after the
warm-up, and whether every stall was logged (as an ``audio_stall`` event) and became a fault.
Its random frames mostly look blocked, so the way is UNSAFE almost always and "recovered"
(never played while UNSAFE) is rare: :class:`RecoveryTally` counts the fault episodes that
ended while the way was SAFE, each of which owes a "recovered", so that a broken one shows.
"""

from __future__ import annotations

import json
import resource
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from walkaid.bench.live import percentiles_ms, rss_mib, synthetic_frames
from walkaid.runtime.scheduler import HAZARD_SOUNDS

FLICKER_EVERY_S, FLICKER_S = 7.0, 0.4  # a gap the debounce must ride through without a fault
DROPOUT_EVERY_S, DROPOUT_S = 45.0, 2.5  # a real loss: one fault, one recovery
STALL_S = 4.0
ON_TIME_S = 0.050  # a tick later than this after its due time counts as late


class RecoveryTally:
    """From the tick records: the fault episodes that ended while the way was SAFE, and what followed each.

    Each owes a "recovered", unless a hazard (or urgent) sound or a new fault comes first and
    makes it moot; ``unanswered`` are those neither followed (a broken "recovered", or one the
    run's end cut off).
    """

    def __init__(self) -> None:
        self.ended_safe = 0  # fault episodes whose first tick without the fault was SAFE
        self.recovered = 0  # of them: a "recovered" played before any hazard sound or new fault
        self.cut_off = 0  # of them: a hazard or urgent sound, or a new fault, came first
        self._in_fault = False
        self._owed = False

    def observe(self, record) -> None:
        if self._in_fault and record.fault is None and record.state == "SAFE":
            self.ended_safe += 1
            self._owed = True
        self._in_fault = record.fault is not None
        if self._owed:
            if record.sound == "recovered":
                self.recovered += 1
                self._owed = False
            elif record.fault is not None or record.sound in HAZARD_SOUNDS:
                self.cut_off += 1
                self._owed = False

    @property
    def unanswered(self) -> int:
        return self.ended_safe - self.recovered - self.cut_off


class FlickeringCapture:
    """A fake ``cv2.VideoCapture`` paced at ``fps``, dark on the schedule above."""

    def __init__(self, width_px: int, height_px: int, fps: float, started_s: float, seed: int = 0, fisheye=None,
                 layout: str = "mono"):
        self._frames = synthetic_frames(width_px, height_px, 4, seed, fisheye, layout)
        self._period_s = 1.0 / fps
        self._started_s = started_s
        self._next_s = time.monotonic()
        self._i = 0

    def _t(self) -> float:
        return time.monotonic() - self._started_s

    def _in_dropout(self) -> bool:
        return self._t() % DROPOUT_EVERY_S > DROPOUT_EVERY_S - DROPOUT_S

    def isOpened(self) -> bool:
        return not self._in_dropout()

    def grab(self) -> bool:
        self._next_s = max(self._next_s + self._period_s, time.monotonic() - self._period_s)
        delay = self._next_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if self._in_dropout():  # unplugged: reads fail, and reopening fails until it is back
            time.sleep(self._period_s)
            return False
        flicker_left_s = self._t() % FLICKER_EVERY_S - (FLICKER_EVERY_S - FLICKER_S)
        if flicker_left_s > 0:  # no frames for a moment, no error
            time.sleep(FLICKER_S - flicker_left_s)
        self._i += 1
        return True

    def retrieve(self):
        frame = self._frames[self._i % len(self._frames)].copy()
        frame[0, 0, 0] = self._i % 256  # never bit-identical: this camera is not frozen
        return True, frame

    def release(self) -> None:
        pass


class StallingDevice:
    """A sound output that takes everything, except during a stall, when every call blocks."""

    name = "stalling test device"

    def __init__(self, stalls_at_s: list[float], stall_s: float, started_s: float, played: list[float]):
        self._stalls_at_s = stalls_at_s
        self._stall_s = stall_s
        self._started_s = started_s
        self._played = played

    def _wait_out_stall(self) -> None:
        t = time.monotonic() - self._started_s
        for at_s in self._stalls_at_s:
            if at_s <= t < at_s + self._stall_s:
                time.sleep(at_s + self._stall_s - t)

    def check(self) -> None:
        self._wait_out_stall()

    def play(self, samples: np.ndarray, at_s: float) -> None:
        self._wait_out_stall()
        self._played.append(time.monotonic() - self._started_s)

    def close(self, at_s: float | None = None) -> None:
        pass


def run_soak(config, seconds: float, warmup_s: float | None = None) -> dict[str, Any]:
    """Run the loop for ``seconds`` in real time; returns the figures :func:`format_soak` prints.

    The two stalls begin at one third and two thirds of the run and last ``STALL_S`` (less
    in a short run, so that they do not overlap)."""
    from walkaid.data.fisheye import frame_layout
    from walkaid.runtime.camera import CameraSource
    from walkaid.runtime.clock import SystemClock
    from walkaid.runtime.events import EventLog, EventLogger
    from walkaid.runtime.guard import GuardedSink
    from walkaid.runtime.live import frame_wait_s
    from walkaid.runtime.loop import Loop, build_loop_parts

    config = config.model_copy(deep=True)
    warmup_s = min(60.0, seconds / 4) if warmup_s is None else warmup_s
    clock = SystemClock()
    stalls_at_s = [seconds / 3, 2 * seconds / 3]
    stall_s = min(STALL_S, seconds / 6)
    played: list[float] = []

    def on_event(event: dict) -> None:
        event_log.write({**event, "t_s": clock.now()})

    cam = config.camera
    sink = GuardedSink(lambda: StallingDevice(stalls_at_s, stall_s, started_s, played), stall_after_s=config.audio.stall_after_s,
                       reopen_min_s=config.audio.reopen_min_s, reopen_max_s=config.audio.reopen_max_s, on_event=on_event)
    parts = build_loop_parts(config, sink=sink, clock=clock)  # a refused model or view: before anything opens or starts
    tmp = tempfile.TemporaryDirectory(prefix="walkaid-soak-")
    events_path = Path(tmp.name) / "events.jsonl"
    event_log = EventLog(events_path, max_bytes=10_000_000_000, backups=0, background=True)  # as the live aid
    started_s = time.monotonic()
    sink.start()
    source = CameraSource("flickering test camera", clock, width_px=cam.width_px, height_px=cam.height_px, fps=cam.fps,
                          reconnect_min_s=cam.reconnect_min_s, reconnect_max_s=cam.reconnect_max_s,
                          opener=lambda d, w, h, f: FlickeringCapture(w, h, f, started_s, fisheye=config.fisheye,
                                                                      layout=frame_layout(parts["model"].channels)))
    source.open()
    lateness_s: list[float] = []
    faults: list[tuple[float, str]] = []
    memory: dict[str, float] = {}
    recoveries = RecoveryTally()

    def observe(record) -> None:
        recoveries.observe(record)
        lateness_s.append(record.t_s - record.scheduled_s - record.timings_s.get("grab", 0.0))  # not the wait for a fresh frame
        if record.sound == "fault":
            faults.append((record.t_s - started_s, record.fault))
        if "rss_start_mib" not in memory and record.t_s - started_s >= warmup_s:
            memory["rss_start_mib"] = rss_mib()[0]

    loop = Loop(source=source, clock=clock, observers=[EventLogger(event_log), observe],
                frame_wait_s=frame_wait_s(source, config.rate.inference_hz), watchdog_s=config.rate.watchdog_s, **parts)
    timer = threading.Timer(seconds, loop.stop)
    usage0, loop_started_s = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    timer.start()
    try:
        loop.start(config.rate.inference_hz)
    finally:
        timer.cancel()
        source.close()
        sink.close(clock.now())
    usage1 = resource.getrusage(resource.RUSAGE_SELF)
    wall_s = time.monotonic() - loop_started_s  # the loop's own time, the window the CPU and the due ticks are counted in
    rss_end = rss_mib()[0]
    event_log.close()
    events = [json.loads(line) for line in events_path.read_text().splitlines()]
    tmp.cleanup()
    stall_events = [e for e in events if e.get("event") == "audio_stall"]
    stalls_logged = sum(any(at_s <= e["t_s"] - started_s <= at_s + 1.5 for e in stall_events) for at_s in stalls_at_s)
    late = np.asarray(lateness_s)
    summary = loop.summary
    return {
        "seconds": wall_s, "ticks": summary.ticks, "rate_hz": config.rate.inference_hz,
        "expected_ticks": int(wall_s * config.rate.inference_hz),
        "skipped_ticks": summary.skipped_ticks, "lateness_ms": percentiles_ms(lateness_s),
        # a skipped tick was not on time either
        "on_time_fraction": float(np.sum(late <= ON_TIME_S)) / (late.size + summary.skipped_ticks) if late.size else 0.0,
        "rss_start_mib": memory.get("rss_start_mib"), "rss_end_mib": rss_end,
        "cpu_percent_of_one_core": 100 * ((usage1.ru_utime - usage0.ru_utime) + (usage1.ru_stime - usage0.ru_stime)) / wall_s,
        "stalls_injected": len(stalls_at_s), "stalls_logged": stalls_logged, "stall_events": len(stall_events),
        "audio_reopened": sum(e.get("event") == "audio_reopened" for e in events),
        **dict(zip(("first_sound_fault_s", "stall_began_in_sound_fault"), sound_fault_delays(events, started_s, stalls_at_s, stall_s))),
        "fault_episodes": summary.faults, "fault_sounds": summary.sounds.get("fault", 0),
        "recovered_sounds": summary.sounds.get("recovered", 0),
        "fault_episodes_ended_safe": recoveries.ended_safe, "ended_safe_then_recovered": recoveries.recovered,
        "ended_safe_then_cut_off": recoveries.cut_off, "ended_safe_unanswered": recoveries.unanswered,
        "hazard_sounds": summary.sounds.get("hazard", 0) + summary.sounds.get("urgent", 0), "camera_reconnects": source.reconnects,
        "dropouts": int(wall_s // DROPOUT_EVERY_S), "flickers": int(wall_s // FLICKER_EVERY_S),
        "model": getattr(parts["model"], "path", "?"),
    }


def sound_fault_delays(events: list[dict], started_s: float, stalls_at_s: list[float],
                       stall_s: float) -> tuple[list[float | None], list[bool]]:
    """Per stall, the seconds from its start to the onset of a "sound output lost" fault during it
    (None: no fault began while it lasted), and whether such a fault was already sounding when it
    began (an earlier stall's: the onset after it is not this stall's detection)."""
    ticks = [e for e in events if "tick" in e]
    lost = [(e.get("fault") or "").startswith("sound output lost") for e in ticks]
    onsets = [e["t_s"] - started_s for e, now, before in zip(ticks, lost, [False] + lost) if now and not before]
    delays = [next((round(t - at_s, 2) for t in onsets if at_s <= t <= at_s + stall_s), None) for at_s in stalls_at_s]
    already = [next((was for e, was in zip(reversed(ticks), reversed(lost)) if e["t_s"] - started_s < at_s), False)
               for at_s in stalls_at_s]
    return delays, already


def format_soak(r: dict[str, Any]) -> str:
    late = r["lateness_ms"]
    memory = ("RSS not measured after a warm-up (the run was shorter than it)" if r["rss_start_mib"] is None else
              f"RSS {r['rss_start_mib']:.1f} MiB after the warm-up -> {r['rss_end_mib']:.1f} MiB at the end: "
              f"growth {r['rss_end_mib'] - r['rss_start_mib']:+.2f} MiB   [target < 5 MiB]")
    delays = ", ".join(f"{d:g} s" if d is not None else "none (one was already sounding)" if already else "none"
                       for d, already in zip(r["first_sound_fault_s"], r.get("stall_began_in_sound_fault") or [False] * 2))
    lines = [
        f"walkaid bench soak: {r['ticks']} ticks in {r['seconds']:.0f} s at {r['rate_hz']:g} Hz "
        f"(expected {r['expected_ticks']}), {r['skipped_ticks']} skipped; model {r['model']}",
        f"  ticks on time (<= {1000 * ON_TIME_S:.0f} ms late; skipped ones are not): {100 * r['on_time_fraction']:.2f}%   "
        + (f"lateness p50 {late['p50']:.1f}  p99 {late['p99']:.1f}  max {late['max']:.1f} ms" if late else "no tick ran"),
        f"  {memory}",
        f"  CPU {r['cpu_percent_of_one_core']:.1f}% of one core",
        f"  camera: {r['flickers']} short gaps and {r['dropouts']} drop-outs scheduled, {r['camera_reconnects']} reconnects; "
        f"{r['fault_episodes']} fault episodes, {r['fault_sounds']} fault sounds, {r['recovered_sounds']} recovered "
        f"({r['hazard_sounds']} hazard or urgent sounds; \"recovered\" is not played while the way is unsafe)",
        f"  recovered: {r['fault_episodes_ended_safe']} fault episodes ended while the way was SAFE: "
        f"{r['ended_safe_then_recovered']} followed by \"recovered\", {r['ended_safe_then_cut_off']} cut off first by a "
        f"hazard or a new fault, {r['ended_safe_unanswered']} neither   [target 0; {r['recovered_sounds']} \"recovered\" played in all]",
        f"  sound: {r['stalls_injected']} stalls injected, {r['stalls_logged']} logged ({r['stall_events']} audio_stall events, "
        f"{r['audio_reopened']} reopens); a sound-output fault began after each stall began: {delays}",
    ]
    return "\n".join(lines)
