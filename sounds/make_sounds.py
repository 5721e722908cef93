#!/usr/bin/env python3
"""Write the warning sounds as WAV files (deterministic; the signals are ``walkaid.runtime.tones``).

    python sounds/make_sounds.py            # rewrite the WAV files beside this script
    python sounds/make_sounds.py --out DIR  # somewhere else (e.g. to try a change)

How they are designed, and why: ``walkaid/runtime/tones.py``; edit ``PULSES`` there and rerun.
``sounds/README.md`` says what each sound means.
"""

from __future__ import annotations

import argparse
import sys
import wave
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout without installing
from walkaid.runtime.tones import PULSES, SAMPLE_RATE_HZ, make  # noqa: E402


def write_wav(path: Path, samples: np.ndarray, sample_rate_hz: int = SAMPLE_RATE_HZ) -> None:
    """16-bit mono PCM."""
    pcm = np.round(np.clip(samples, -1, 1) * 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sample_rate_hz)
        w.writeframes(pcm.tobytes())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent, help="folder for the WAV files")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name in PULSES:
        samples = make(name)
        write_wav(args.out / f"{name}.wav", samples)
        print(f"{name}.wav  {len(samples) / SAMPLE_RATE_HZ:.2f} s")


if __name__ == "__main__":
    main()
