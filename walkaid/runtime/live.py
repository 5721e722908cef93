"""Assembling and running the live aid: start-up checks, signals, clean shutdown.

Order matters for the wearer: the signal handlers go in first (Ctrl-C and SIGTERM work at
any point, start-up included), then the event log (a start-up failure is logged too), then
the sound output (no audible output: refuse to start), then the model, the camera and the
recorder. Every device call at start-up and shutdown has a time limit, so the aid never
hangs: a signal ends it within a few seconds with exit code 130 (SIGINT) or 143 (SIGTERM).

The aid never falls silent without saying so. Once the sound output is open, every way the
run ends after start-up plays the fault sound ("do not rely on it") before the sound output
closes: a refused start, a signal, the end of a video given as the camera, and an error no one
foresaw (which is then raised as it was).
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from pathlib import Path

from walkaid.errors import Interrupted, UserError
from walkaid.runtime.signals import Signals

log = logging.getLogger(__name__)

# Shutdown waits at most this long for the recorder to write what is queued.
RECORDER_CLOSE_S = 3.0
STUCK_EXIT_MIN_S = 5.0  # a signal's stop waits this long (or two watchdog periods) for a hung tick


def _announce_fault(sink, sounds, clock, volume: float, loop=None, recorder=None) -> None:
    """Play the fault sound and let it finish (the aid did not start, or stopped: the wearer must hear it);
    counted among ``loop``'s sounds, so the stop event says it was played, and in the recording's sounds.csv."""
    from walkaid.runtime.scheduler import Sound

    try:
        now_s = clock.now()
        sink.play(sounds.render(Sound.FAULT, 0.0, volume), now_s, Sound.FAULT)
        if loop is not None:
            loop.summary.sounds[Sound.FAULT.value] += 1
        if recorder is not None:
            recorder.note_stop_sound(now_s, f"stopped: {loop.summary.stopped_by}" if loop is not None else "stopped")
        end_s = now_s + sounds.durations_s[Sound.FAULT] + 0.1
        clock.sleep_until(end_s)
        sink.close(end_s)
    except Exception:  # the start-up error itself matters more than the sound
        log.exception("could not play the fault sound")


def frame_wait_s(source, rate_hz: float) -> float:
    """How long a tick may wait for a frame captured after it began (cameras only)."""
    fps = getattr(source, "fps", None)
    if not fps:
        return 0.0
    return min(1.5 / fps, 0.25 / rate_hz)


def _open_event_log(config):
    from walkaid.runtime.events import EventLog, event_log_path, event_log_problem

    if not config.logging.event_log:
        return None
    path = event_log_path(config.logging.event_log)
    problem = event_log_problem(path)
    if problem:
        raise UserError(f"logging.event_log {path}: {problem}")
    try:
        return EventLog(path, config.logging.max_bytes, config.logging.backups, background=True)
    except OSError as exc:
        raise UserError(f"logging.event_log {path}: cannot write: {exc.strerror}") from None


NONE_BACKEND_REFUSED = ("audio.backend none plays nothing: `walkaid run` does not start a silent aid (auto or an "
                        "audible backend for the wearer; recording writes a WAV file, for tests; none is for `walkaid bench`)")


def _open_audio(config, clock, event_log):
    """The guarded sink; no audible output (unless recording was named) refuses the start."""
    from walkaid.runtime.audio import AudioError
    from walkaid.runtime.guard import open_sink

    if config.audio.backend == "none":
        raise UserError(NONE_BACKEND_REFUSED)

    def on_event(event: dict) -> None:
        if event_log is not None:
            event_log.write({**event, "t_s": clock.now(), "wall_time": round(time.time(), 3)})

    try:
        return open_sink(config.audio, origin_s=clock.now(), on_event=on_event)
    except AudioError as exc:
        if config.audio.backend == "recording":
            raise UserError(f"audio.backend {config.audio.backend}: {exc}") from None
        # (a missing libportaudio2 is named in exc itself, by the sounddevice backend)
        raise UserError(f"{exc}: the aid would be silent, so it does not start (check the sound card and "
                        "audio.device; audio.backend: recording only writes a WAV file, for tests)") from None


def run_live(config, record_dir: str | None = None, max_ticks: int | None = None, clock=None, opener=None,
             allow_untrained: bool = False) -> int:
    """``walkaid run``: returns the exit code (0, or 130 / 143 after a signal); start-up
    problems raise UserError (exit 2), a signal during start-up :class:`Interrupted`.

    An untrained model (``walkaid export --untrained``: its p means nothing) is refused unless
    ``allow_untrained`` (plumbing tests of the loop)."""
    from walkaid.data.fisheye import config_for_walk
    from walkaid.runtime.camera import make_source, opencv_opener
    from walkaid.runtime.sources import WalkSource
    from walkaid.runtime.clock import SystemClock
    from walkaid.runtime.events import EventLogger
    from walkaid.runtime.loop import Loop, build_loop_parts
    from walkaid.runtime.model import check_camera_channels, load_model
    from walkaid.runtime.sounds import SoundBank, sound_problems, sounds_dir_error

    clock = clock or SystemClock()
    signals = Signals().install()
    closer = _Closer()
    event_log = sink = source = recorder = loop = None
    try:
        event_log = _open_event_log(config)
        # a folder of the caregiver's own sounds with a problem is refused, with the shipped fault sound
        problems = (sound_problems(config.audio.sounds_dir, config.audio.sample_rate_hz)
                    if config.audio.sounds_dir is not None else [])
        sounds = SoundBank(config.audio.sample_rate_hz, None if problems else config.audio.sounds_dir)
        sink = _open_audio(config, clock, event_log)
        if problems:
            raise sounds_dir_error(config.audio.sounds_dir, problems)
        try:
            with signals.deferred():  # importing torch must not be interrupted half-way
                model = load_model(config.model.path, threads=config.model.threads)
            check_camera_channels(model)  # before the camera opens
            if getattr(getattr(model, "info", None), "metadata", {}).get("untrained") and not allow_untrained:
                raise UserError(f"{config.model.path}: an UNTRAINED model (its warnings mean nothing): the aid does not "
                                "walk with it (--allow-untrained runs it for plumbing tests only)")
            source = make_source(config.camera, clock, opener or opencv_opener)
            source.open()
            if isinstance(source, WalkSource):  # read through the walk's own circle, as replay reads it
                config = config_for_walk(config, source.walk.meta, str(config.camera.device))
            observers = [EventLogger(event_log)] if event_log else []
            if record_dir:
                from walkaid.data.fisheye import frame_layout
                from walkaid.runtime.recording import WalkRecorder

                recorder = WalkRecorder(record_dir, fps=config.rate.inference_hz, queue_frames=config.logging.record_queue_frames,
                                        fisheye_config=config.fisheye, model_layout=frame_layout(model.channels),
                                        source=f"walkaid run {source.name}")
                observers.append(recorder)
        except OSError as exc:
            raise UserError(f"cannot write {exc.filename}: {exc.strerror} (check --record)") from None
        def view_warning(words: str | None, fault: bool) -> None:  # also in the event log: the caregiver reads it there
            if event_log:
                event_log.write({"event": "camera_view", "t_s": clock.now(), "wall_time": round(time.time(), 3),
                                 "warning": words, "fault": fault})

        parts = build_loop_parts(config, model=model, sink=sink, clock=clock, sounds=sounds, on_view_warning=view_warning)
        loop = Loop(source=source, clock=clock, observers=observers, frame_wait_s=frame_wait_s(source, config.rate.inference_hz),
                    watchdog_s=config.rate.watchdog_s, **parts)
        if event_log:
            event_log.write({"event": "start", "t_s": clock.now(), "wall_time": round(time.time(), 3), "source": source.name,
                             "model": config.model.path,
                             "audio": sink.name, "hysteresis": config.hysteresis.resolved()})
        log.info("running: %s, %s, %.1f Hz, sound via %s; events logged to %s", source.name, config.model.path,
                 config.rate.inference_hz, sink.name, event_log.path if event_log else "nowhere (logging.event_log: null)")
        signals.stuck_exit_s = max(STUCK_EXIT_MIN_S, 2 * (config.rate.watchdog_s or 0.0))
        signals.on_stuck = lambda signum: _close_down_stuck(signum, loop, sounds, config, signals, recorder, sink, event_log,
                                                            clock, closer)
        signals.loop = loop
        if signals.received is None:
            loop.start(config.rate.inference_hz, max_ticks)
        else:
            loop.finished.set()  # stopped before it started: no tick to wait for
        _leave_to_the_signal_thread_unless(closer.take("main"))
        if signals.received is not None:
            loop.summary.stopped_by = signal.Signals(signals.received).name
        _announce_fault(sink, sounds, clock, config.audio.volume, loop, recorder)  # stopped: the silence that follows is not "all clear"
        if signals.received is not None:  # a signal during that last sound: the exit code says so, and so does the record
            loop.summary.stopped_by = signal.Signals(signals.received).name
    except (UserError, Interrupted) as exc:
        _leave_to_the_signal_thread_unless(closer.take("main"))
        signals.heard()
        if loop is not None:  # the stop record says why, not the default "--max-ticks reached"
            loop.summary.stopped_by = (signal.Signals(signals.received).name if signals.received is not None
                                       else "SIGINT" if isinstance(exc, Interrupted) else f"error: {exc}")
        if event_log:
            event_log.write({"event": "stopped" if loop else "start_failed", "t_s": clock.now(),
                             "wall_time": round(time.time(), 3), "reason": str(exc)})
        if sink is not None:  # the wearer hears that it did not start (or stopped), whatever the reason
            _announce_fault(sink, sounds, clock, config.audio.volume, loop, recorder)
        raise
    except Exception as exc:  # a defect: the aid stops, and the wearer must hear that it did
        _leave_to_the_signal_thread_unless(closer.take("main"))
        if loop is not None:
            loop.summary.stopped_by = f"crashed: {type(exc).__name__}: {exc}"
        if event_log:
            event_log.write({"event": "crashed", "t_s": clock.now(), "wall_time": round(time.time(), 3),
                             "reason": f"{type(exc).__name__}: {exc}"})
        if sink is not None:
            _announce_fault(sink, sounds, clock, config.audio.volume, loop, recorder)
        raise
    finally:
        _leave_to_the_signal_thread_unless(closer.take("main"))
        _shut_down(signals, source, recorder, sink, event_log, loop, clock)
    summary = loop.summary
    log.info("stopped after %d ticks (%s); sounds: %s", summary.ticks, summary.stopped_by, dict(summary.sounds) or "none")
    return signals.exit_code


class _Closer:
    """Who closes the run down: the main thread once its loop returned, or the signal thread when a
    tick hangs past a signal (:class:`walkaid.runtime.signals.Signals`), never both."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.owner: str | None = None

    def take(self, who: str) -> bool:
        with self._lock:
            if self.owner is None:
                self.owner = who
            return self.owner == who


def _leave_to_the_signal_thread_unless(owned: bool) -> None:
    """The main thread, when the signal thread owns the close-down (a tick hung past a signal): it waits
    for the exit that thread makes, and no further Ctrl-C cuts that close-down short."""
    while not owned:
        try:
            threading.Event().wait()
        except BaseException:  # a further signal: keep waiting
            pass


def _close_down_stuck(signum, loop, sounds, config, signals, recorder, sink, event_log, clock, closer: _Closer) -> bool:
    """A signal came while a tick hangs (the signal thread; the process exits next): the fault sound,
    the recording and the event log closed, the stop record saying so. The source is left alone:
    it may be what hangs. False, doing nothing, when the loop came back in time after all."""
    if loop.finished.is_set() or not closer.take("signal"):
        return False
    signals.ignore_further()  # Ctrl-C pressed again and again must not cut the close-down short
    loop.summary.stopped_by = f"{signal.Signals(signum).name}: a tick hung, exited without it"
    _announce_fault(sink, sounds, clock, config.audio.volume, loop, recorder)
    _shut_down(signals, None, recorder, sink, event_log, loop, clock)
    return True


def _shut_down(signals, source, recorder, sink, event_log, loop, clock) -> None:
    """Release everything within a few seconds whatever hangs; the event log is closed last."""
    try:
        if source is not None:
            source.close()
        if recorder is not None:
            recorder.close(timeout_s=RECORDER_CLOSE_S)
        if sink is not None:
            sink.close(clock.now())
        if event_log and loop is not None:
            s = loop.summary
            event_log.write({"event": "stop", "t_s": clock.now(), "ticks": s.ticks, "skipped_ticks": s.skipped_ticks,
                             "sounds": dict(s.sounds), "faults": s.faults, "model_errors": s.model_errors,
                             "stopped_by": s.stopped_by, "audio": sink.name if sink is not None else None,
                             "audio_stalls": getattr(sink, "stalls", 0), "audio_failures": getattr(sink, "failures", 0),
                             "audio_late_starts": getattr(sink, "late_starts", 0)})
    finally:
        if event_log:
            event_log.close()
        signals.restore()
