"""Audio sinks: where the warning sounds go.

Every sink has one job, ``play(samples, at_s, sound)``: start this (N, 2) float32 stereo buffer now,
*replacing* whatever is still playing (so sounds never overlap and a higher-priority sound
interrupts cleanly), and ``close(at_s)``. ``sound`` says which warning the buffer is (the
guard ranks a late backlog by it; a backend ignores it). Backends:

- :class:`SoundDeviceSink`: the primary. ONE long-lived ``sounddevice.OutputStream`` whose
  callback copies from the current buffer under a lock (``sd.play`` can neither overlap nor
  interrupt cleanly and reopens the device every time).
- :class:`SimpleAudioSink`: optional fallback (simpleaudio is unmaintained; import guarded).
- :class:`CommandSink`: the last audible fallback, a player command found on PATH (aplay,
  paplay, pw-play) run once per sound.
- :class:`RecordingSink`: writes exactly what would have played, time-aligned, to a WAV file;
  times come from the caller, so it works with a virtual clock (replay, tests). It never
  overwrites a file.
- :class:`NullSink`: discards (``audio.backend: none``; measuring).

:class:`GuardedSink` is what the live loop plays through: every device call (open, play, the
health check, close) runs on a worker thread, and a call that takes longer than
``stall_after_s`` (a device that stopped taking samples) or fails is a lost device. The loop
never waits for the device: it reads :attr:`GuardedSink.problem` each tick (a fault), the
guard logs the event, abandons the stuck thread and reopens the audible chain with backoff.
:func:`open_sink` builds it; ``walkaid run`` refuses to start when no audible backend opens,
unless the recording backend was asked for by name. The buffers come from the sound bank
(:mod:`walkaid.runtime.sounds`).
"""

from __future__ import annotations

import atexit
import itertools
import logging
import os
import queue
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import wave
from pathlib import Path
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from walkaid.runtime.scheduler import PRIORITY, Sound

log = logging.getLogger(__name__)


class AudioError(RuntimeError):
    """An audio backend cannot play (missing library, no device, stream died)."""


class AudioSink(Protocol):
    """Plays stereo float32 buffers; ``play`` replaces the current sound."""

    name: str

    def play(self, samples: np.ndarray, at_s: float, sound: Sound | None = None) -> None:
        """Start ``samples`` (N, 2) float32 in [-1, 1] at clock time ``at_s``, cutting off the current sound;
        ``sound``: which warning it is (None: not said)."""

    def close(self, at_s: float | None = None) -> None:
        """Let go of the device or file (a recording is completed up to ``at_s``)."""


# --------------------------------------------------------------------------- backends


class NullSink:
    """Plays nothing; counts what it was asked to play."""

    name = "none"

    def __init__(self) -> None:
        self.played = 0

    def play(self, samples: np.ndarray, at_s: float, sound: Sound | None = None) -> None:
        self.played += 1

    def close(self, at_s: float | None = None) -> None:
        pass


class SoundDeviceSink:
    """One long-lived sounddevice OutputStream; ``play`` swaps the buffer its callback reads."""

    name = "sounddevice"

    def __init__(self, sample_rate_hz: int = 44100, device: int | str | None = None, block_frames: int = 512,
                 stall_after_s: float = 0.5):
        # A running stream calls back every block; no callback for stall_after_s means the device hung.
        self.stall_after_s = stall_after_s
        try:
            import sounddevice as sd
        except (ImportError, OSError) as exc:  # OSError: the PortAudio library is missing
            raise AudioError(f"sounddevice unavailable: {exc} (install libportaudio2)") from None
        self._lock = threading.Lock()
        self._buffer: np.ndarray | None = None
        self._position = 0
        self._failed: str | None = None
        self.last_callback_monotonic_s = time.monotonic()
        self.last_pickup_monotonic_s: float | None = None  # when the callback began the latest sound
        try:
            self._stream = sd.OutputStream(
                samplerate=sample_rate_hz,
                channels=2,
                dtype="float32",
                blocksize=block_frames,
                device=device,
                latency="low",
                callback=self._callback,
                finished_callback=self._finished,
            )
            self._stream.start()
        except Exception as exc:  # PortAudioError, ValueError (bad device), ...
            raise AudioError(f"cannot open the sound output ({device if device is not None else 'default'}): {exc}") from None
        self.output_latency_s = float(self._stream.latency)
        log.info("sound output: sounddevice, %s Hz, latency %.0f ms", sample_rate_hz, 1000 * self.output_latency_s)

    def _callback(self, outdata, frames, time_info, status) -> None:
        self.last_callback_monotonic_s = time.monotonic()
        with self._lock:
            buffer = self._buffer
            if buffer is None:
                outdata.fill(0)
                return
            if self._position == 0:
                self.last_pickup_monotonic_s = self.last_callback_monotonic_s
            n = min(frames, len(buffer) - self._position)
            outdata[:n] = buffer[self._position:self._position + n]
            outdata[n:] = 0
            self._position += n
            if self._position >= len(buffer):
                self._buffer = None

    def _finished(self) -> None:
        self._failed = self._failed or "the sound stream stopped"

    def check(self) -> None:
        """Raise AudioError when the stream died or stopped asking for samples."""
        if self._failed or not self._stream.active:
            raise AudioError(self._failed or "the sound stream is not running")
        silent_s = time.monotonic() - self.last_callback_monotonic_s
        if silent_s > self.stall_after_s:
            raise AudioError(f"the sound device stopped taking samples ({silent_s:.1f} s)")

    def play(self, samples: np.ndarray, at_s: float, sound: Sound | None = None) -> None:
        self.check()
        with self._lock:
            self._buffer = np.ascontiguousarray(samples, dtype=np.float32)
            self._position = 0

    @property
    def idle(self) -> bool:
        """True once the current sound has been handed to the device completely."""
        with self._lock:
            return self._buffer is None

    def close(self, at_s: float | None = None) -> None:
        self._failed = self._failed or "closed"
        try:
            self._stream.stop()
            self._stream.close()
        except Exception as exc:  # closing a dead device must not mask the shutdown
            log.debug("closing the sound stream: %s", exc)


class SimpleAudioSink:
    """simpleaudio fallback: one PlayObject at a time, stopped before the next starts."""

    name = "simpleaudio"

    def __init__(self, sample_rate_hz: int = 44100):
        try:
            import simpleaudio
        except ImportError as exc:
            raise AudioError(f"simpleaudio unavailable: {exc}") from None
        self._sa = simpleaudio
        self._rate = sample_rate_hz
        self._current = None

    def play(self, samples: np.ndarray, at_s: float, sound: Sound | None = None) -> None:
        pcm = np.ascontiguousarray(np.round(np.clip(samples, -1, 1) * 32767).astype("<i2"))
        try:
            if self._current is not None:
                self._current.stop()
            self._current = self._sa.play_buffer(pcm, 2, 2, self._rate)
        except Exception as exc:
            raise AudioError(f"simpleaudio failed: {exc}") from None

    def close(self, at_s: float | None = None) -> None:
        if self._current is not None:
            self._current.stop()


PLAYER_COMMANDS: tuple[tuple[str, ...], ...] = (("aplay", "-q"), ("paplay",), ("pw-play",))


class CommandSink:
    """The last audible fallback: a player command run on a WAV file per sound.

    The first of ``commands`` found on PATH is used. Opening plays 50 ms of silence and
    waits for the player to succeed, so a player without a working output is refused at
    once rather than silently failing later. A new sound stops the one still playing; a
    player that exits with an error is reported at the next ``play`` or ``check``.
    """

    name = "command"
    PROBE_TIMEOUT_S = 3.0

    def __init__(self, sample_rate_hz: int = 44100, commands: Sequence[Sequence[str]] = PLAYER_COMMANDS):
        found = next(((shutil.which(c[0]), c) for c in commands if shutil.which(c[0])), None)
        if found is None:
            raise AudioError(f"no player command on PATH (tried {', '.join(c[0] for c in commands)})")
        self.command = [found[0], *found[1][1:]]
        self.name = f"command {Path(found[0]).name}"
        self._rate = sample_rate_hz
        self._dir = Path(tempfile.mkdtemp(prefix="walkaid-sound-"))
        self._files = itertools.cycle([self._dir / "a.wav", self._dir / "b.wav"])
        self._process: subprocess.Popen | None = None
        self._stopped_by_us = False
        self.play(np.zeros((sample_rate_hz // 20, 2), np.float32), 0.0)
        try:
            code = self._process.wait(timeout=self.PROBE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.close()
            raise AudioError(f"{self.name}: 50 ms of silence took over {self.PROBE_TIMEOUT_S:g} s to play") from None
        if code != 0:
            self.close()
            raise AudioError(f"{self.name}: the player failed (exit code {code}): no working sound output")

    def check(self) -> None:
        process = self._process
        if process is not None and not self._stopped_by_us and process.poll() not in (None, 0):
            raise AudioError(f"{self.name}: the player failed (exit code {process.returncode})")

    def _stop_current(self) -> None:
        process, self._process = self._process, None
        if process is not None and process.poll() is None:
            self._stopped_by_us = True
            process.terminate()
            try:
                process.wait(timeout=0.5)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=0.5)

    def play(self, samples: np.ndarray, at_s: float, sound: Sound | None = None) -> None:
        self.check()
        self._stop_current()
        path = next(self._files)
        with wave.open(str(path), "wb") as w:
            w.setnchannels(2)
            w.setsampwidth(2)
            w.setframerate(self._rate)
            w.writeframes(np.round(np.clip(samples, -1, 1) * 32767).astype("<i2").tobytes())
        try:
            self._process = subprocess.Popen([*self.command, str(path)], stdin=subprocess.DEVNULL,
                                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        except OSError as exc:
            raise AudioError(f"{self.name}: cannot start the player: {exc.strerror}") from None
        self._stopped_by_us = False

    def close(self, at_s: float | None = None) -> None:
        self._stop_current()
        shutil.rmtree(self._dir, ignore_errors=True)


def default_recording_path() -> Path:
    """A new file under the cache folder (``~/.cache/walkaid/audio/``), never the current folder."""
    from walkaid.resources import cache_dir

    folder = cache_dir() / "audio"
    stem = f"walkaid-audio-{time.strftime('%Y%m%d-%H%M%S')}"
    for n in itertools.count():
        path = folder / (f"{stem}.wav" if n == 0 else f"{stem}-{n}.wav")
        if not path.exists():
            return path
    raise AssertionError("unreachable")


class RecordingSink:
    """Writes what would have played to a 16-bit stereo WAV, sample-aligned to the caller's clock.

    Sample ``i`` of the file is clock time ``origin_s + i / sample_rate_hz`` (``origin_s``
    defaults to the first ``play``). A new sound cuts off the current one, as on a speaker.
    The header is patched and the file flushed on every write, so a crash leaves a playable file.
    An existing file is refused (AudioError), never overwritten.
    """

    name = "recording"
    _CHUNK = 1 << 16

    def __init__(self, path: str | Path, sample_rate_hz: int = 44100, origin_s: float | None = None):
        self.path = Path(path)
        self.sample_rate_hz = sample_rate_hz
        self.origin_s = origin_s
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "xb")
        except FileExistsError:
            raise AudioError(f"the audio recording {self.path} already exists (a recording is never overwritten: "
                             "move it away or set audio.recording_path to a new file)") from None
        except OSError as exc:
            raise AudioError(f"cannot write the audio recording {self.path}: {exc.strerror}") from None
        self._wav = wave.open(self._file, "wb")
        self._wav.setnchannels(2)
        self._wav.setsampwidth(2)
        self._wav.setframerate(sample_rate_hz)
        self._wav.writeframes(b"")
        self._written = 0
        self._current: np.ndarray | None = None
        self._position = 0
        self._closed = False

    def _index(self, at_s: float) -> int:
        if self.origin_s is None:
            self.origin_s = at_s
        return max(self._written, int(round((at_s - self.origin_s) * self.sample_rate_hz)))

    def _advance_to(self, index: int) -> None:
        while self._written < index:
            n = min(index - self._written, self._CHUNK)
            chunk = np.zeros((n, 2), dtype=np.float32)
            if self._current is not None:
                take = min(n, len(self._current) - self._position)
                chunk[:take] = self._current[self._position:self._position + take]
                self._position += take
                if self._position >= len(self._current):
                    self._current = None
            self._wav.writeframes(np.round(np.clip(chunk, -1, 1) * 32767).astype("<i2").tobytes())
            self._written += n
        self._file.flush()

    def play(self, samples: np.ndarray, at_s: float, sound: Sound | None = None) -> None:
        if self._closed:
            raise AudioError("the audio recording is closed")
        try:
            self._advance_to(self._index(at_s))
        except OSError as exc:
            raise AudioError(f"cannot write the audio recording {self.path}: {exc.strerror}") from None
        self._current = np.asarray(samples, dtype=np.float32)
        self._position = 0

    def close(self, at_s: float | None = None) -> None:
        """Complete the file up to ``at_s`` and the end of the sound playing then."""
        if self._closed:
            return
        self._closed = True
        try:
            if at_s is not None and self.origin_s is not None:
                self._advance_to(self._index(at_s))
            if self._current is not None:
                self._advance_to(self._written + len(self._current) - self._position)
            self._wav.close()
        except OSError as exc:
            log.error("audio recording %s incomplete: %s", self.path, exc.strerror)
        finally:
            self._file.close()


def _let_the_process_exit() -> None:
    """sounddevice's exit handler stops every open stream, and a stalled one never stops: with a
    device thread left behind, the interpreter would hang at exit. Without the handler it exits."""
    sounddevice = sys.modules.get("sounddevice")
    if sounddevice is not None and hasattr(sounddevice, "_exit_handler"):
        atexit.unregister(sounddevice._exit_handler)


class LateStarts:
    """Whether a sound output keeps starting its sounds late (a pure state machine fed with lateness).

    Call :meth:`update` once per sound with how long after it was asked for its play call had
    returned (by then it has started). ``in_a_row`` sounds in a row later than ``late_s`` make
    the output slow; the next sound on time ends it (the loop's
    :class:`~walkaid.runtime.faults.FaultDebounce` then holds the fault for ``recover_after_s``,
    as for a stall). A device just under the stall limit is never lost, yet every warning it
    plays comes late: the wearer is told, through the same fault.
    """

    def __init__(self, late_s: float, in_a_row: int = 3):
        self.late_s = late_s
        self.in_a_row = in_a_row
        self._late_s: list[float] = []  # the lateness of the latest sounds in a row that were late
        self.problem: str | None = None

    def update(self, late_s: float) -> str | None:
        """The problem ("sound output slow: ...") after a sound that started ``late_s`` late, or None."""
        if late_s <= self.late_s:
            self._late_s.clear()
            self.problem = None
            return None
        self._late_s = [*self._late_s, late_s][-self.in_a_row:]
        if len(self._late_s) == self.in_a_row:
            self.problem = (f"sound output slow: the last {self.in_a_row} sounds started at least {min(self._late_s):.1f} s "
                            f"late (over {self.late_s:g} s)")
        return self.problem


class GuardedSink:
    """Plays through a backend on a worker thread, so a hung or lost device never blocks the loop.

    ``open_backend()`` returns a working sink or raises AudioError (:func:`audible_chain`).
    ``play`` only queues the sound. The worker opens the backend, plays, and between sounds
    calls the backend's ``check()`` (if it has one) every ``check_every_s``. A supervisor
    thread watches the worker: a call that runs longer than ``stall_after_s`` is a stall. A
    stall or a failure sets :attr:`problem` (the loop reports it as a fault; a loss that healed
    before the loop looked is still reported once), calls
    ``on_event`` (the event log) and hands the device to a fresh worker, which reopens the
    chain, waiting ``reopen_min_s`` doubling up to ``reopen_max_s`` between failed attempts.
    A stuck worker is abandoned (a daemon thread); what is queued meanwhile is not lost: the
    most important sound still current plays as soon as a device opens again. A device slower than
    the loop (each call just under ``stall_after_s``) does not build a backlog: a sound that waited
    over ``LATE_S`` gives way to the most important one waiting (by the scheduler's ``PRIORITY``; of
    equals the newest, which is what the scheduler wants heard now), so a late fault or "stop" is
    never dropped for a later status or alive tick. A device that keeps up plays every sound in turn.
    A device that keeps starting sounds late (``LATE_IN_A_ROW`` in a row over ``LATE_S`` after
    ``play``, however long each call: just under ``stall_after_s`` is no stall) sets
    :attr:`problem` to "sound output slow: ..." (:class:`LateStarts`) until a sound starts on time:
    the loop reports it as a fault, as a lost one.
    """

    QUEUE_SOUNDS = 16
    STALE_S = 2.0  # a sound queued longer than this while no device worked is not played late
    LATE_S = 0.5  # a sound that waited longer for a slow device gives way to the most important one waiting
    LATE_IN_A_ROW = 3  # this many sounds in a row that started over LATE_S late: the output is slow (a fault)
    HEALTHY_S = 10.0  # a device that worked this long and then fails is reopened without waiting
    OPEN_S = 4.0  # opening may take longer than a call to an open device (a player's probe, a sound server)

    def __init__(self, open_backend: Callable[[], AudioSink], *, stall_after_s: float = 0.5, reopen_min_s: float = 0.5,
                 reopen_max_s: float = 5.0, check_every_s: float = 0.1, on_event: Callable[[dict], None] | None = None):
        self._open_backend = open_backend
        self.stall_after_s = stall_after_s
        self.reopen_min_s = reopen_min_s
        self.reopen_max_s = reopen_max_s
        self.check_every_s = check_every_s
        self.on_event = on_event
        self.name = "none yet"
        self._problem: str | None = "the sound output is not open yet"
        self._unread_loss: str | None = None  # the last loss, until the loop has read :attr:`problem`
        self.stalls = self.failures = self.opens = 0
        self.late_starts = 0  # sounds that started over LATE_S after they were asked for
        self._late = LateStarts(self.LATE_S, self.LATE_IN_A_ROW)
        self._left_behind: list[threading.Thread] = []
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._opened = threading.Event()
        self._generation = 0
        self._queue: queue.Queue = queue.Queue(self.QUEUE_SOUNDS)
        self._busy: tuple[int, float, str] | None = None  # (generation, since monotonic, what) of the call running
        self._next_open_s = 0.0
        self._opened_at_s = float("-inf")
        self._backoff_s = reopen_min_s
        self._worker: threading.Thread | None = None
        self._supervisor = threading.Thread(target=self._supervise, name="walkaid-audio-supervisor", daemon=True)

    @property
    def problem(self) -> str | None:
        """Why there is no working sound output, or None. The loop reads this once a tick: a loss
        that healed since the previous read (a reopen faster than a tick) is returned this once,
        so no fault goes unreported. A device that works but keeps starting sounds late is "sound output
        slow: ..." (:class:`LateStarts`)."""
        with self._lock:
            current, missed, self._unread_loss = self._problem, self._unread_loss, None
        return current or missed or self._late.problem

    # -- the loop's side: nothing here waits for the device

    def start(self, timeout_s: float = 5.0) -> "GuardedSink":
        """Open the first backend; AudioError if none opens within ``timeout_s`` (start-up refusal)."""
        self._start_worker()
        self._supervisor.start()
        deadline = time.monotonic() + timeout_s
        while not self._opened.wait(0.05):
            if self.failures or self.stalls or time.monotonic() > deadline:
                problem = self.problem if self.failures or self.stalls else f"opening the sound output took over {timeout_s:g} s"
                self.close(timeout_s=0.5)
                raise AudioError(problem.removeprefix("sound output lost: "))
        return self

    def play(self, samples: np.ndarray, at_s: float, sound: Sound | None = None) -> None:
        self._put(("play", samples, at_s, time.monotonic(), sound))

    def _put(self, item: tuple) -> None:
        with self._lock:
            while True:
                try:
                    self._queue.put_nowait(item)
                    return
                except queue.Full:  # the device is gone for now: the oldest waiting sound goes
                    try:
                        self._queue.get_nowait()
                    except queue.Empty:
                        pass

    def close(self, at_s: float | None = None, timeout_s: float = 2.0) -> None:
        """Finish what is queued and let go of the device, waiting at most ``timeout_s``."""
        if self._closing.is_set():
            return
        self._put(("close", at_s))
        self._closing.set()  # a worker waiting to reopen stops; one with a device closes it first
        worker = self._worker
        if worker is not None:
            worker.join(timeout_s)
        if worker is not None and worker.is_alive():
            self._left_behind.append(worker)
            _let_the_process_exit()
            log.error("the sound output (%s) did not close within %.1f s: left behind", self.name, timeout_s)
        if self._supervisor.is_alive():
            self._supervisor.join(1.0)

    @property
    def stuck(self) -> bool:
        """A device call never returned (its thread was left behind): the process should not wait for it at exit."""
        return any(thread.is_alive() for thread in self._left_behind)

    # -- worker and supervisor

    def _event(self, kind: str, **fields: Any) -> None:
        if self.on_event is not None:
            try:
                self.on_event({"event": kind, **fields})
            except Exception:  # the log must not take the audio down with it
                log.exception("audio event not logged")

    def _start_worker(self) -> None:
        with self._lock:
            self._generation += 1
            self._worker = threading.Thread(target=self._work, args=(self._generation,),
                                            name=f"walkaid-audio-{self._generation}", daemon=True)
            self._worker.start()

    def _call(self, generation: int, what: str, function: Callable, *args):
        marker = self._busy = (generation, time.monotonic(), what)
        try:
            return function(*args)
        finally:
            if self._busy is marker:
                self._busy = None

    def _lost(self, generation: int, reason: str, kind: str) -> bool:
        """Record a lost device (failed, stalled, or a reopen that failed); False if ``generation`` was replaced.

        A device that had worked for ``HEALTHY_S`` is reopened at once; one that keeps failing
        waits ``reopen_min_s``, doubling up to ``reopen_max_s``, so a broken device is not
        hammered (nor a stuck thread left behind on every tick).
        """
        with self._lock:
            if generation != self._generation:
                return False
            self._problem = self._unread_loss = f"sound output lost: {reason}"
            now_s = time.monotonic()
            if kind != "reopen_failed" and now_s - self._opened_at_s > self.HEALTHY_S:
                self._backoff_s = self.reopen_min_s
                self._next_open_s = now_s
            else:
                self._next_open_s = now_s + self._backoff_s
                self._backoff_s = min(self.reopen_max_s, 2 * self._backoff_s)
        # before any device opened, start() refuses with this reason in one line: no log line beside it
        (log.error if self.opens else log.debug)("sound output (%s): %s", self.name, reason)
        self._event("audio_" + kind, backend=self.name, reason=reason)
        return True

    def _work(self, generation: int) -> None:
        sink: AudioSink | None = None
        requests = self._queue
        while generation == self._generation:
            if sink is None:
                if self._closing.wait(max(0.0, self._next_open_s - time.monotonic())):
                    return
                try:
                    sink = self._call(generation, "open", self._open_backend)
                except Exception as exc:
                    self._lost(generation, str(exc), "reopen_failed")
                    self.failures += 1  # after _lost: start() reads problem as soon as this is non-zero
                    continue
                if generation != self._generation:  # opened too late: a fresh worker has taken over
                    self._quiet_close(sink)
                    return
                self._opened_with(sink, requests)
            try:
                request = requests.get(timeout=self.check_every_s)
            except queue.Empty:
                if self._closing.is_set():
                    break
                request = None
            try:
                if request is None:
                    check = getattr(sink, "check", None)
                    if check is not None:
                        self._call(generation, "check", check)
                elif request[0] == "play":
                    request = self._most_important_if_late(request, requests)
                    if request[0] == "play":
                        self._call(generation, "play", sink.play, request[1], request[2])
                        if generation == self._generation:  # not a stalled call that returned after all
                            # how late it started: after play(), or after this device opened (a reopened
                            # device is not late for what waited while none worked)
                            self._started_late(time.monotonic() - max(request[3], self._opened_at_s))
                if self._problem is not None and generation == self._generation:
                    self._problem = None  # a reopened device counts as back once a call has gone through
                if request is not None and request[0] == "close":  # close: complete the recording up to the given time
                    self._call(generation, "close", sink.close, request[1])
                    return
            except Exception as exc:  # the device failed: close it here (the supervisor times that) and reopen
                self._lost(generation, str(exc), "failed")
                self.failures += 1
                self._call(generation, "close", self._quiet_close, sink)
                sink = None
        if sink is not None:
            self._quiet_close(sink)

    def _started_late(self, late_s: float) -> None:
        """Count a sound that started ``late_s`` after ``play``; log when the output turns slow or is on time again."""
        was = self._late.problem
        if late_s > self.LATE_S:
            self.late_starts += 1
        with self._lock:
            problem = self._late.update(late_s)
        if problem is not None and was is None:
            log.error("sound output (%s): %s", self.name, problem.removeprefix("sound output slow: "))
            self._event("audio_slow", backend=self.name, late_s=round(late_s, 3))
        elif problem is None and was is not None:
            log.info("sound output (%s): sounds start on time again", self.name)
            self._event("audio_on_time", backend=self.name, late_s=round(late_s, 3))

    def _opened_with(self, sink: AudioSink, requests: queue.Queue) -> None:
        first = self.opens == 0
        self.opens += 1
        with self._lock:
            self._late = LateStarts(self.LATE_S, self.LATE_IN_A_ROW)  # a new device: its own lateness
        self.name = sink.name
        if first:  # a reopened one stays "lost" until a call to it has gone through
            self._problem = None
        self._opened_at_s = time.monotonic()
        log.info("sound output: %s%s", sink.name, "" if first else " (reopened)")
        self._event("audio_open" if first else "audio_reopened", backend=sink.name)
        self._opened.set()  # after the event: whoever start() returns to finds "audio_open" already logged
        # (so an event log slower than start()'s timeout_s makes start() refuse a device that did open)
        if first:
            return
        with self._lock:  # sounds queued while no device worked: only the most important still current
            waiting = self._drain(requests)
            now_s = time.monotonic()
            current = [item for item in waiting if item[0] == "play" and now_s - item[3] < self.STALE_S]
            if current:
                requests.put_nowait(_most_important(current))
            for item in waiting:
                if item[0] != "play":
                    requests.put_nowait(item)

    def _most_important_if_late(self, request: tuple, requests: queue.Queue) -> tuple:
        """``request``, or when it waited over ``LATE_S`` the most important of it and the sounds waiting
        behind it (:func:`_most_important`: a backlog played in turn would make every warning later);
        the skipped ones are logged."""
        if time.monotonic() - request[3] <= self.LATE_S:
            return request
        with self._lock:
            waiting = self._drain(requests)
            plays = [item for item in waiting if item[0] == "play"]
            for item in waiting:
                if item[0] != "play":
                    requests.put_nowait(item)
        if not plays:
            return request
        chosen = _most_important([request, *plays])
        log.warning("sound output (%s) is behind: %d late sound(s) skipped, the most important (%s) plays", self.name,
                    len(plays), chosen[4].value if chosen[4] is not None else "unnamed")
        self._event("audio_behind", backend=self.name, skipped=len(plays))
        return chosen

    @staticmethod
    def _drain(requests: queue.Queue) -> list[tuple]:
        """Everything waiting in ``requests``, oldest first (the caller holds the lock and puts back what stays)."""
        waiting = []
        while True:
            try:
                waiting.append(requests.get_nowait())
            except queue.Empty:
                return waiting

    @staticmethod
    def _quiet_close(sink: AudioSink, at_s: float | None = None) -> None:
        try:
            sink.close(at_s)
        except Exception as exc:  # closing a dead device must not mask the failure
            log.debug("closing the sound output: %s", exc)

    def _supervise(self) -> None:
        while not self._closing.wait(min(0.05, self.stall_after_s / 4)):
            busy = self._busy
            if busy is None:
                continue
            generation, since_s, what = busy
            stuck_s = time.monotonic() - since_s
            if stuck_s > (self.OPEN_S if what == "open" else self.stall_after_s) and self._lost(
                generation, f"the device's {what} call has not returned for {stuck_s:.1f} s (stalled)",
                "reopen_failed" if what == "open" else "stall",
            ):
                self.stalls += 1
                self._left_behind.append(self._worker)
                _let_the_process_exit()
                self._start_worker()


def _most_important(plays: list[tuple]) -> tuple:
    """The play request to keep of ``plays`` (oldest first): the highest :data:`~walkaid.runtime.scheduler.PRIORITY`
    (fault > hazard and urgent > ready and recovered > alive), the newest of equals. A sound whose kind
    was not given ranks with the fault: nothing unnamed is dropped for a tick."""
    top = max(PRIORITY.values())
    return max(reversed(plays), key=lambda item: top if item[4] is None else PRIORITY[item[4]])


def audible_chain(audio_config, first: str | None = None) -> Callable[[], AudioSink]:
    """``open_backend`` for :class:`GuardedSink`: the first audible backend that opens.

    Order: sounddevice, simpleaudio, a player command (``first`` moves one to the front).
    Raises AudioError naming why each one failed.
    """
    rate = audio_config.sample_rate_hz
    makers: dict[str, Callable[[], AudioSink]] = {
        "sounddevice": lambda: SoundDeviceSink(rate, audio_config.device, audio_config.block_frames, audio_config.stall_after_s),
        "simpleaudio": lambda: SimpleAudioSink(rate),
        "command": lambda: CommandSink(rate),
    }
    order = sorted(makers, key=lambda name: name != first)

    def open_backend() -> AudioSink:
        failures = []
        for name in order:
            try:
                return makers[name]()
            except Exception as exc:  # one broken backend must not stop the others being tried
                failures.append(f"{name}: {exc}")
        raise AudioError("no audible sound output (" + "; ".join(failures) + ")")

    return open_backend


def open_sink(audio_config, origin_s: float | None = None, *, on_event: Callable[[dict], None] | None = None,
              timeout_s: float = 5.0) -> GuardedSink:
    """The started sink for ``audio.backend``; AudioError when it cannot open (``walkaid run`` refuses).

    ``auto`` and the audible names open the audible chain; ``recording`` writes
    ``audio.recording_path`` (default :func:`default_recording_path`) and ``none`` discards.
    """
    backend = audio_config.backend
    if backend == "recording":
        path = audio_config.recording_path or default_recording_path()
        log.warning("audio.backend is recording: the warnings are written to %s, not played", path)
        open_backend: Callable[[], AudioSink] = lambda: RecordingSink(path, audio_config.sample_rate_hz, origin_s)  # noqa: E731
    elif backend == "none":
        log.warning("audio.backend is none: warnings are not played")
        open_backend = NullSink
    else:
        open_backend = audible_chain(audio_config, None if backend == "auto" else backend)
    sink = GuardedSink(open_backend, stall_after_s=audio_config.stall_after_s, reopen_min_s=audio_config.reopen_min_s,
                       reopen_max_s=audio_config.reopen_max_s, on_event=on_event)
    return sink.start(timeout_s)
