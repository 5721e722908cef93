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
    or unreadable file is logged and the sound made from its signal (:mod:`walkaid.runtime.tones`),
    so a damaged install still warns, with six sounds the wearer can tell apart.
    """

    def __init__(self, sample_rate_hz: int = 44100, directory: str | Path | None = None):
        self.sample_rate_hz = sample_rate_hz
        self.directory = Path(directory) if directory else shipped_dir("sounds")
        self.samples: dict[Sound, np.ndarray] = {}
        for sound in Sound:
            path = self.directory / f"{sound.value}.wav"
            try:
                self.samples[sound] = _read_wav_mono(path, sample_rate_hz)
            except (OSError, wave.Error, EOFError, ValueError) as exc:
                log.error("sound %s unusable (%s); making it from its signal instead", path, exc)
                self.samples[sound] = tones.make(sound.value, sample_rate_hz)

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


def check_sounds_dir(directory: str | Path) -> None:
    """A :class:`UserError` naming every unusable file of a folder given as ``audio.sounds_dir``.

    `walkaid config check` and `walkaid run` refuse such a folder; elsewhere (replay, tune)
    :class:`SoundBank` makes the unusable sounds from their signals and logs it.
    """
    problems = sound_problems(directory)
    if problems:
        raise sounds_dir_error(directory, problems)


def sound_problems(directory: str | Path) -> list[str]:
    """What makes a folder of warning sounds unusable, one line per file, then any two that sound alike
    ([] = all six are fine and distinct)."""
    problems, read = [], {}
    for sound in Sound:
        path = Path(directory) / f"{sound.value}.wav"
        try:
            read[sound] = _read_wav_mono(path, 44100)
            heard = band_rms(read[sound], 44100)
            if sound in WARNING_SOUNDS and heard < MIN_WARNING_RMS:
                problems.append(f"{sound.value}.wav: too quiet for a warning (RMS {heard:.3f} of full scale over its loudest "
                                f"{1000 * LOUDEST_S:.0f} ms, at least {MIN_WARNING_RMS:g}: the shipped {sound.value}.wav "
                                "has more than twice that, so that the lowest volume is still heard)")
        except FileNotFoundError:
            problems.append(f"{sound.value}.wav is missing")
        except (OSError, wave.Error, EOFError, ValueError) as exc:
            problems.append(f"{sound.value}.wav: {_reason(exc)}")
    groups: list[list[Sound]] = []  # the sounds that match the first of their group
    for sound, data in read.items():
        group = next((g for g in groups if _alike(read[g[0]], data)), None)
        if group is None:
            groups.append([sound])
        else:
            group.append(sound)
    for group in (g for g in groups if len(g) > 1):
        names = [f"{s.value}.wav" for s in group]
        problems.append(f"{', '.join(names[:-1])} and {names[-1]} sound the same (the wearer could not tell their "
                        "meanings apart)")
    return problems


def _reason(exc: BaseException) -> str:
    """Words for why a file could not be read (the wave module's EOFError and some of its errors have none)."""
    if isinstance(exc, EOFError):
        return "not a whole WAV file (it ends before its header does: empty, or cut short)"
    if isinstance(exc, wave.Error):
        return f"not a WAV file that can be read ({exc or 'no RIFF header'})"
    return str(exc) or type(exc).__name__


def _alike(a: np.ndarray, b: np.ndarray) -> bool:
    """Two sounds of the same length whose waveforms match, whatever their levels."""
    if len(a) != len(b):
        return False
    a, b = a - a.mean(), b - b.mean()
    scale = float(np.linalg.norm(a) * np.linalg.norm(b))
    return scale > 0 and float(np.dot(a, b)) / scale > SAME_SOUND_CORRELATION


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


def _read_wav_mono(path: Path, sample_rate_hz: int) -> np.ndarray:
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
    if len(data) < declared:
        raise ValueError(f"cut short: its header says {declared / rate:.2f} s, it holds {len(data) / rate:.2f} s")
    if len(data) / rate < MIN_SOUND_S:
        raise ValueError(f"{1000 * len(data) / rate:.0f} ms long (at least {1000 * MIN_SOUND_S:.0f} ms is heard as a sound)")
    if len(data) / rate > MAX_SOUND_S:
        raise ValueError(f"{len(data) / rate:.1f} s long (at most {MAX_SOUND_S:g} s: a sound holds up every other)")
    heard = band_rms(data, rate)
    if heard < MIN_BAND_RMS:
        low, high = AUDIBLE_BAND_HZ
        raise ValueError(f"almost silent (RMS {heard:.3f} of full scale over its loudest {1000 * LOUDEST_S:.0f} ms between "
                         f"{low:g} and {high:g} Hz, at least {MIN_BAND_RMS:g} is heard)")
    return resample(data, rate, sample_rate_hz)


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
