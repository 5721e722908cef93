"""Audio sinks: where the warning sounds go.

Every sink has one job, ``play(samples, at_s, sound)``: start this (N, 2) float32 stereo buffer now,
*replacing* whatever is still playing (so sounds never overlap and a higher-priority sound
interrupts cleanly), and ``close(at_s)``. ``sound`` says which warning the buffer is (the
guard, :mod:`walkaid.runtime.guard`, ranks a late backlog by it; a backend ignores it). Backends:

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

:func:`audible_chain` opens the first audible backend that works. The live loop never calls a
backend itself: it plays through :class:`walkaid.runtime.guard.GuardedSink`, which runs them on a
worker thread (:func:`walkaid.runtime.guard.open_sink` builds it for ``audio.backend``). The
buffers come from the sound bank (:mod:`walkaid.runtime.sounds`).
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import shutil
import subprocess
import tempfile
import threading
import time
import wave
import weakref
from pathlib import Path
from typing import Callable, Protocol, Sequence

import numpy as np

from walkaid.runtime.scheduler import Sound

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
    player that exits with an error is reported at the next ``play`` or ``check``. So is one that
    hangs (as ``aplay`` waits while another program holds the device): still running
    ``HANG_AFTER_S`` after its sound should have ended, or, while sounds come faster than that
    (a hazard repeating every second), still running ``OVERRUN_S`` after its end when the next
    sound comes, twice in a row.
    """

    name = "command"
    PROBE_TIMEOUT_S = 3.0
    HANG_AFTER_S = 2.0
    OVERRUN_S = 0.25  # a player's own start and drain take well under this
    OVERRUNS = 2

    def __init__(self, sample_rate_hz: int = 44100, commands: Sequence[Sequence[str]] = PLAYER_COMMANDS):
        found = next(((shutil.which(c[0]), c) for c in commands if shutil.which(c[0])), None)
        if found is None:
            raise AudioError(f"no player command on PATH (tried {', '.join(c[0] for c in commands)})")
        self.command = [found[0], *found[1][1:]]
        self.name = f"command {Path(found[0]).name}"
        self._rate = sample_rate_hz
        self._dir = Path(tempfile.mkdtemp(prefix="walkaid-sound-"))
        # removed at close, or at the latest when the process ends (a close cut short by a second Ctrl-C)
        self._remove_dir = weakref.finalize(self, shutil.rmtree, self._dir, ignore_errors=True)
        self._files = itertools.cycle([self._dir / "a.wav", self._dir / "b.wav"])
        self._process: subprocess.Popen | None = None
        self._stopped_by_us = False
        self._sound_s = 0.0  # the length of the sound the player was given
        self._started_s = 0.0  # time.monotonic() when it was started
        self._overruns = 0  # players in a row still running when the next sound came, past their sound's end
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
        if process is None or self._stopped_by_us:
            return
        code = process.poll()
        if code not in (None, 0):
            raise AudioError(f"{self.name}: the player failed (exit code {code})")
        running_s = time.monotonic() - self._started_s
        if code is None and running_s > self._sound_s + self.HANG_AFTER_S:
            raise AudioError(f"{self.name}: the player has not finished a {self._sound_s:.2f} s sound in {running_s:.1f} s "
                             "(it hangs: another program holding the sound device?)")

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
        process = self._process
        if process is not None and not self._stopped_by_us:
            overran_s = time.monotonic() - self._started_s - self._sound_s
            self._overruns = self._overruns + 1 if process.poll() is None and overran_s > self.OVERRUN_S else 0
            if self._overruns >= self.OVERRUNS:
                raise AudioError(f"{self.name}: {self._overruns} players in a row were still running "
                                 f"{overran_s:.1f} s or more after their sound should have ended (they hang: another "
                                 "program holding the sound device?)")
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
        self._sound_s, self._started_s = len(samples) / self._rate, time.monotonic()

    def close(self, at_s: float | None = None) -> None:
        self._stop_current()
        self._remove_dir()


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
            with contextlib.suppress(OSError, ValueError):  # closed now, or its __del__ writes to a closed file at exit
                self._wav.close()
            self._file.close()


def audible_chain(audio_config, first: str | None = None) -> Callable[[], AudioSink]:
    """``open_backend`` for :class:`~walkaid.runtime.guard.GuardedSink`: the first audible backend that opens.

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
                sink = makers[name]()
            except Exception as exc:  # one broken backend must not stop the others being tried
                failures.append(f"{name}: {exc}")
                continue
            if failures:  # e.g. audio.device not found: the wearer hears another output, and the log says why
                log.warning("%s (%s): playing through %s instead", "sound output failed" if len(failures) == 1 else
                            "sound outputs failed", "; ".join(failures), sink.name)
            return sink
        raise AudioError("no audible sound output (" + "; ".join(failures) + ")")

    return open_backend
