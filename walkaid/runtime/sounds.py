"""The warning sounds: the bank the loop plays from, and the check of a folder of them.

:class:`SoundBank` loads the six warning sounds from the WAV files in ``sounds/`` (or
``audio.sounds_dir``) as mono float32 at the output rate; a missing or unusable file is logged and
the sound made from its signal (:mod:`walkaid.runtime.tones`). :func:`render` applies pan and
volume, giving the (N, 2) float32 stereo buffer a sink plays (:mod:`walkaid.runtime.audio`).
:func:`check_sounds_dir` and :func:`sound_problems` judge a folder given as ``audio.sounds_dir``
(every sound there, 16-bit PCM, audible, at most ``MAX_SOUND_S`` long).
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
MIN_PEAK = 0.05  # of full scale; the shipped "alive" tick, the softest, peaks at 0.15
MAX_SOUND_S = 1.5  # the shipped "fault", the longest, lasts 0.70 s


def check_sounds_dir(directory: str | Path) -> None:
    """A :class:`UserError` naming every unusable file of a folder given as ``audio.sounds_dir``.

    `walkaid config check` and `walkaid run` refuse such a folder; elsewhere (replay, tune)
    :class:`SoundBank` makes the unusable sounds from their signals and logs it.
    """
    from walkaid.errors import UserError

    problems = sound_problems(directory)
    if problems:
        raise UserError(f"audio.sounds_dir {str(directory)!r}: {'; '.join(problems)} (it needs all six warning sounds, "
                        f"16-bit PCM WAV, audible, at most {MAX_SOUND_S:g} s each: see sounds/README.md; null = the "
                        "sounds shipped with walkaid)")


def sound_problems(directory: str | Path) -> list[str]:
    """What makes a folder of warning sounds unusable, one line per file ([] = all six are fine)."""
    problems = []
    for sound in Sound:
        path = Path(directory) / f"{sound.value}.wav"
        try:
            _read_wav_mono(path, 44100)
        except FileNotFoundError:
            problems.append(f"{sound.value}.wav is missing")
        except (OSError, wave.Error, EOFError, ValueError) as exc:
            problems.append(f"{sound.value}.wav: {exc}")
    return problems


def _read_wav_mono(path: Path, sample_rate_hz: int) -> np.ndarray:
    with wave.open(str(path), "rb") as w:
        if w.getsampwidth() != 2:
            raise ValueError("only 16-bit PCM WAV files are supported")
        channels, rate = w.getnchannels(), w.getframerate()
        data = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(np.float32) / 32767.0
    if data.size == 0:
        raise ValueError("empty sound")
    data = data.reshape(-1, channels).mean(axis=1)
    if np.abs(data).max() < MIN_PEAK:
        raise ValueError(f"almost silent (peak {np.abs(data).max():.3f} of full scale, at least {MIN_PEAK:g} is heard)")
    if len(data) / rate > MAX_SOUND_S:
        raise ValueError(f"{len(data) / rate:.1f} s long (at most {MAX_SOUND_S:g} s: a sound holds up every other)")
    if rate != sample_rate_hz:
        n_out = int(round(len(data) * sample_rate_hz / rate))
        data = np.interp(np.arange(n_out) * rate / sample_rate_hz, np.arange(len(data)), data).astype(np.float32)
    return data
