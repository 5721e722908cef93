"""The warning sounds: the bank the loop plays from, and the check of a folder of them.

:class:`SoundBank` loads the six warning sounds from the WAV files in ``sounds/`` (or
``audio.sounds_dir``) as mono float32 at the output rate; a missing or unusable file is logged and
the sound made from its signal (:mod:`walkaid.runtime.tones`). :func:`render` applies pan and
volume, giving the (N, 2) float32 stereo buffer a sink plays (:mod:`walkaid.runtime.audio`).
:func:`check_sounds_dir` and :func:`sound_problems` judge a folder given as ``audio.sounds_dir``
(every sound there, 16-bit PCM, audible in the band where its notes lie, ``MIN_SOUND_S`` to
``MAX_SOUND_S`` long, no two alike).
"""

from __future__ import annotations

import logging
import wave
from pathlib import Path

import numpy as np

from walkaid.resources import shipped_dir
from walkaid.runtime import tones
from walkaid.runtime.direction import pan_gains
from walkaid.runtime.scheduler import Sound

log = logging.getLogger(__name__)


class SoundBank:
    """The warning sounds as mono float32 at ``sample_rate_hz``, loaded from WAV files.

    ``directory`` defaults to the shipped sounds (:func:`walkaid.resources.shipped_dir`). A missing
    or unusable file (:func:`read_sound`) is logged and the sound made from its signal
    (:mod:`walkaid.runtime.tones`), so a damaged install still warns, with six sounds the wearer can
    tell apart; two files that sound alike are logged.
    """

    def __init__(self, sample_rate_hz: int = 44100, directory: str | Path | None = None):
        self.sample_rate_hz = sample_rate_hz
        self.directory = Path(directory) if directory else shipped_dir("sounds")
        self.samples: dict[Sound, np.ndarray] = {}
        for sound in Sound:
            path = self.directory / f"{sound.value}.wav"
            try:
                self.samples[sound] = read_sound(path, sound, sample_rate_hz)
            except Exception as exc:  # a bad file of any kind: the wearer still hears this sound
                log.error("sound %s unusable (%s); making it from its signal instead", path, _reason(exc))
                self.samples[sound] = tones.make(sound.value, sample_rate_hz)
        for line in alike_lines(self.samples):
            log.warning("%s: %s", self.directory, line)

    @property
    def durations_s(self) -> dict[Sound, float]:
        return {sound: len(x) / self.sample_rate_hz for sound, x in self.samples.items()}

    def render(self, sound: Sound, pan: float = 0.0, volume: float = 1.0) -> np.ndarray:
        """The sound as a (N, 2) float32 stereo buffer, panned and scaled."""
        return render(self.samples[sound], pan, volume)


def render(mono: np.ndarray, pan: float, volume: float) -> np.ndarray:
    """Mono -> (N, 2) float32 with the constant-power pan law and master volume."""
    left, right = pan_gains(pan)
    out = np.empty((len(mono), 2), dtype=np.float32)
    out[:, 0] = mono * (left * volume)
    out[:, 1] = mono * (right * volume)
    return out


# A warning sound must be heard and must not hold the others up (sounds never overlap).
MIN_BAND_RMS = 0.03  # of full scale, over the loudest 50 ms in the audible band; the shipped "alive" tick, the softest: 0.06
# The sounds that tell the wearer to act are held to more: at the lowest volume (config.MIN_VOLUME) the shipped
# ones still reach the ear (hazard 0.36, urgent 0.50, fault 0.42 by the same measure).
MIN_WARNING_RMS = 0.15
WARNING_SOUNDS = (Sound.HAZARD, Sound.URGENT, Sound.FAULT)
AUDIBLE_BAND_HZ = (150.0, 6000.0)  # where the warning sounds' notes lie (523 to 1319 Hz, with their harmonics)
LOUDEST_S = 0.05  # long enough that a lone click or the step at the end of a cut-off tone counts for little
MIN_SOUND_S = 0.03  # the shipped "alive" tick, the shortest, lasts 0.04 s
MAX_SOUND_S = 1.5  # the shipped "fault", the longest, lasts 0.70 s
RATE_RANGE_HZ = (8000, 192000)
SAME_SOUND_CORRELATION = 0.95  # two files this alike would be heard as one sound


def sounds_dir_error(directory: str | Path, problems: list[str]):
    """The :class:`UserError` for a folder given as ``audio.sounds_dir`` with these problems."""
    from walkaid.errors import UserError

    return UserError(f"audio.sounds_dir {str(directory)!r}: {'; '.join(problems)} (it needs all six warning sounds, "
                     f"16-bit PCM WAV, audible, {MIN_SOUND_S:g} to {MAX_SOUND_S:g} s each, no two alike: see sounds/README.md; "
                     "null = the sounds shipped with walkaid)")


def check_sounds_dir(directory: str | Path, sample_rate_hz: int = 44100) -> None:
    """A :class:`UserError` naming every unusable file of a folder given as ``audio.sounds_dir``.

    `walkaid config check` and `walkaid run` refuse such a folder; elsewhere (replay, tune)
    :class:`SoundBank` makes the unusable sounds from their signals and logs it.
    """
    problems = sound_problems(directory, sample_rate_hz)
    if problems:
        raise sounds_dir_error(directory, problems)


def sound_problems(directory: str | Path, sample_rate_hz: int = 44100) -> list[str]:
    """What makes a folder of warning sounds unusable at the output rate ``sample_rate_hz``, one line per
    file, then the sounds that sound alike ([] = all six are fine and distinct)."""
    problems, read = [], {}
    for sound in Sound:
        path = Path(directory) / f"{sound.value}.wav"
        try:
            read[sound] = read_sound(path, sound, sample_rate_hz)
        except FileNotFoundError:
            problems.append(f"{sound.value}.wav is missing")
        except Exception as exc:  # whatever is wrong with a file is said, never a crash
            problems.append(f"{sound.value}.wav: {_reason(exc)}")
    return problems + alike_lines(read)


def alike_lines(samples: dict[Sound, np.ndarray]) -> list[str]:
    """A line for each group of sounds that sound the same (the first of a group and each like it)."""
    groups: list[list[Sound]] = []
    for sound, data in samples.items():
        group = next((g for g in groups if _alike(samples[g[0]], data)), None)
        if group is None:
            groups.append([sound])
        else:
            group.append(sound)
    lines = []
    for group in (g for g in groups if len(g) > 1):
        names = [f"{s.value}.wav" for s in group]
        lines.append(f"{', '.join(names[:-1])} and {names[-1]} sound the same (the wearer could not tell their "
                     "meanings apart)")
    return lines


def _reason(exc: BaseException) -> str:
    """Words for why a file could not be read (the wave module's EOFError and some of its errors have none)."""
    if isinstance(exc, EOFError):
        return "not a whole WAV file (it ends before its header does: empty, or cut short)"
    if isinstance(exc, wave.Error):
        return f"not a WAV file that can be read ({exc or 'no RIFF header'})"
    if isinstance(exc, (ValueError, OSError)) and str(exc):
        return str(exc)
    return f"not a WAV file that can be read (a damaged header: {type(exc).__name__}{f': {exc}' if str(exc) else ''})"


def _alike(a: np.ndarray, b: np.ndarray) -> bool:
    """Two sounds whose waveforms match at some delay, whatever their levels and polarity."""
    a, b = a - a.mean(), b - b.mean()
    scale = float(np.linalg.norm(a) * np.linalg.norm(b))
    if scale == 0:
        return False
    size = 1 << (len(a) + len(b) - 1).bit_length()
    correlation = np.fft.irfft(np.fft.rfft(a, size) * np.conj(np.fft.rfft(b, size)), size)
    return float(np.max(np.abs(correlation))) / scale > SAME_SOUND_CORRELATION


def band_rms(data: np.ndarray, rate_hz: int) -> float:
    """RMS of the loudest ``LOUDEST_S`` of ``data`` in ``AUDIBLE_BAND_HZ``: what a listener hears of it
    (a constant offset, a lone click, an ultrasonic or infrasonic tone give almost nothing)."""
    spectrum = np.fft.rfft(data.astype(np.float64))
    freqs = np.fft.rfftfreq(len(data), 1.0 / rate_hz)
    spectrum[(freqs < AUDIBLE_BAND_HZ[0]) | (freqs > AUDIBLE_BAND_HZ[1])] = 0.0
    heard = np.fft.irfft(spectrum, len(data))
    window = max(1, min(len(heard), int(round(LOUDEST_S * rate_hz))))
    energy = np.concatenate([[0.0], np.cumsum(heard**2)])
    return float(np.sqrt(np.max(energy[window:] - energy[:-window]) / window))


def read_sound(path: Path, sound: Sound, sample_rate_hz: int) -> np.ndarray:
    """``sound``'s file as mono float32 at ``sample_rate_hz``; ValueError (or the wave module's errors) when it
    cannot serve as that sound: not 16-bit PCM, a sample rate outside ``RATE_RANGE_HZ``, cut short, too
    short or long, or not heard at the output rate (and a warning sound too quiet)."""
    data, rate = _read_wav_mono(path)
    out = resample(data, rate, sample_rate_hz)
    heard = band_rms(out, sample_rate_hz)
    low, high = AUDIBLE_BAND_HZ[0], min(AUDIBLE_BAND_HZ[1], sample_rate_hz / 2)
    at = f" played at {sample_rate_hz} Hz (audio.sample_rate_hz)" if sample_rate_hz < rate else ""
    if heard < MIN_BAND_RMS:
        raise ValueError(f"not heard as a sound{at}: RMS {heard:.3f} of full scale over its loudest {1000 * LOUDEST_S:.0f} ms "
                         f"between {low:g} and {high:g} Hz, where the warnings are heard, at least {MIN_BAND_RMS:g} (a "
                         "constant offset, a click or a tone outside that band gives almost none)")
    if sound in WARNING_SOUNDS and heard < MIN_WARNING_RMS:
        raise ValueError(f"too quiet for a warning{at} (RMS {heard:.3f} of full scale over its loudest {1000 * LOUDEST_S:.0f} "
                         f"ms, at least {MIN_WARNING_RMS:g}: the shipped {sound.value}.wav has more than twice that, so "
                         "that the lowest volume is still heard)")
    return out


STREAMED_SIZE = 0xFFFFFF00  # ffmpeg writing to a pipe leaves the sizes at 0xFFFFFFFF: the data runs to the end


def _read_wav_mono(path: Path) -> tuple[np.ndarray, int]:
    """The file's samples, mixed down to mono float32, and its sample rate."""
    with wave.open(str(path), "rb") as w:
        if w.getsampwidth() != 2:
            raise ValueError("only 16-bit PCM WAV files are supported")
        channels, rate, declared = w.getnchannels(), w.getframerate(), w.getnframes()
        if not RATE_RANGE_HZ[0] <= rate <= RATE_RANGE_HZ[1]:
            raise ValueError(f"a sample rate of {rate} Hz ({RATE_RANGE_HZ[0]} to {RATE_RANGE_HZ[1]} Hz)")
        raw = w.readframes(declared)
    data = np.frombuffer(raw[: len(raw) // (2 * channels) * 2 * channels], dtype="<i2").astype(np.float32) / 32767.0
    if data.size == 0:
        raise ValueError("empty sound")
    data = data.reshape(-1, channels).mean(axis=1)
    streamed = declared * 2 * channels >= STREAMED_SIZE
    if not streamed and len(data) < declared - max(1, int(0.01 * rate)):  # a few ms short: a chunk the header miscounts
        raise ValueError(f"cut short: its header says {declared / rate:.3f} s, it holds {len(data) / rate:.3f} s")
    if len(data) / rate < MIN_SOUND_S:
        raise ValueError(f"{1000 * len(data) / rate:.3g} ms long (at least {1000 * MIN_SOUND_S:.0f} ms is heard as a sound)")
    if len(data) / rate > MAX_SOUND_S:
        raise ValueError(f"{len(data) / rate:.1f} s long (at most {MAX_SOUND_S:g} s: a sound holds up every other)")
    return data, rate


def resample(data: np.ndarray, rate_hz: int, to_rate_hz: int) -> np.ndarray:
    """``data`` at ``to_rate_hz``; going down, what lies above the new rate's Nyquist frequency is removed first
    (else it folds back as tones the sound does not have: urgent's 5.3 kHz harmonic as 2.7 kHz at 8 kHz)."""
    if rate_hz == to_rate_hz:
        return data.astype(np.float32)
    if to_rate_hz < rate_hz:
        spectrum = np.fft.rfft(data.astype(np.float64))
        spectrum[np.fft.rfftfreq(len(data), 1.0 / rate_hz) >= 0.5 * to_rate_hz] = 0.0
        data = np.fft.irfft(spectrum, len(data))
    n_out = int(round(len(data) * to_rate_hz / rate_hz))
    return np.interp(np.arange(n_out) * rate_hz / to_rate_hz, np.arange(len(data)), data).astype(np.float32)
