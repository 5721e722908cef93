"""The warning sounds as signals: pulses of a harmonic tone, with a rhythm and contour per meaning.

Alarm-design practice (IEC 60601-1-8, Patterson's guidelines): fundamentals between 500 and
3000 Hz with a few harmonics (a pure sine is hard to localise and easy to miss in noise),
short pulses with soft attack and release (no clicks, not startling), a distinct rhythm and
melodic contour per meaning (rising = good news, falling = something is wrong, steady
repeated pulses = hazard), harmonics above 6 kHz left out (not shrill), and few sounds.

``sounds/make_sounds.py`` writes these as the shipped WAV files; :class:`walkaid.runtime.sounds.SoundBank`
makes one here when its file is missing or damaged, so a broken install still tells the six
meanings apart. ``sounds/README.md`` says what each sound means.
"""

from __future__ import annotations

import numpy as np

SAMPLE_RATE_HZ = 44100
ATTACK_S = 0.015
RELEASE_S = 0.025
# Relative amplitudes of harmonics 1, 2, 3, 4; any above MAX_HARMONIC_HZ are dropped.
HARMONICS = (1.0, 0.45, 0.25, 0.12)
MAX_HARMONIC_HZ = 6000.0

# name: (peak amplitude 0..1, [(onset_s, fundamental_hz, length_s), ...]). The levels rise with what
# the wearer must do: status 0.4, hazard 0.6, urgent 0.84 (about 3.1 and 2.4 dB louder in RMS over
# the pulses; the higher, shorter urgent pulses alone sounded no louder than the hazard's), fault 0.7.
PULSES: dict[str, tuple[float, list[tuple[float, float, float]]]] = {
    # Two rising notes: the aid is running and has seen the way ahead once.
    "ready": (0.4, [(0.00, 660.0, 0.15), (0.22, 880.0, 0.20)]),
    # Three quick rising notes: the camera / model works again after a fault.
    "recovered": (0.4, [(0.00, 523.0, 0.09), (0.13, 659.0, 0.09), (0.26, 784.0, 0.16)]),
    # Three equal pulses at one pitch: obstacle or drop ahead.
    "hazard": (0.6, [(0.00, 988.0, 0.10), (0.16, 988.0, 0.10), (0.32, 988.0, 0.10)]),
    # Five faster, higher pulses in a 3 + 2 rhythm: the hazard persists, stop.
    "urgent": (0.84, [(0.00, 1319.0, 0.07), (0.11, 1319.0, 0.07), (0.22, 1319.0, 0.07),
                     (0.44, 1319.0, 0.07), (0.55, 1319.0, 0.07)]),
    # Two long falling notes: the aid cannot see (camera lost, no fisheye view) or cannot judge (model error).
    "fault": (0.7, [(0.00, 784.0, 0.28), (0.36, 523.0, 0.34)]),
    # One short, soft tick: the aid is alive (optional, off by default).
    "alive": (0.15, [(0.00, 1175.0, 0.04)]),
}


def pulse(fundamental_hz: float, length_s: float, sample_rate_hz: int = SAMPLE_RATE_HZ) -> np.ndarray:
    """One harmonic tone with raised-cosine attack and release, peak 1."""
    n = int(round(length_s * sample_rate_hz))
    t = np.arange(n) / sample_rate_hz
    tone = np.zeros(n)
    for k, amplitude in enumerate(HARMONICS, start=1):
        if k * fundamental_hz <= MAX_HARMONIC_HZ:
            tone += amplitude * np.sin(2 * np.pi * k * fundamental_hz * t)
    envelope = np.ones(n)
    for ramp_s, sl in ((ATTACK_S, slice(None)), (RELEASE_S, slice(None, None, -1))):
        m = min(n // 2, int(round(ramp_s * sample_rate_hz)))
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m)
        envelope[sl][:m] *= ramp
    tone *= envelope
    return tone / np.max(np.abs(tone))


def make(name: str, sample_rate_hz: int = SAMPLE_RATE_HZ) -> np.ndarray:
    """The named sound as mono float32 in [-1, 1]."""
    peak, pulses = PULSES[name]
    end_s = max(onset + length for onset, _, length in pulses)
    out = np.zeros(int(round(end_s * sample_rate_hz)) + 1)
    for onset_s, fundamental_hz, length_s in pulses:
        p = pulse(fundamental_hz, length_s, sample_rate_hz)
        start = int(round(onset_s * sample_rate_hz))
        out[start:start + len(p)] += p
    return (peak * out / np.max(np.abs(out))).astype(np.float32)
