"""The directional cue: pan the hazard sound towards where the obstacle seems to be.

The model returns the residual energy ``|I - I'|`` of the lower half of the view (where the
ground and near obstacles are) in three vertical bands, left / centre / right. Where the
generated "traversable" image differs most from the real one is likely where the obstacle
is. :func:`pan_from_energies` turns the three energies into a pan in [-1 (left), +1 (right)]
and :func:`pan_gains` is the constant-power pan law the audio backends use.

Whether the cue helps is measured offline, on simulated walks with a trained model
(:mod:`walkaid.replay.pan`, ``walkaid tune-pan --walks WALK...``): it is off by default and
should be switched on only if it points to the hazard's side at least 80% of the time.
"""

from __future__ import annotations

import math
from typing import Sequence

# Below this total residual the three bands are noise: centre the sound.
_MIN_TOTAL_ENERGY = 1e-9


def pan_from_energies(energies: Sequence[float], strength: float = 1.0) -> float:
    """Pan in [-1, 1] from (left, centre, right) residual energies: (right - left) / total.

    All energy on one side gives +-``strength``; an even spread or centre-heavy residual gives
    about 0. Negative, NaN or missing energies are treated as 0.
    """
    left, centre, right = (max(0.0, float(e)) if math.isfinite(float(e)) else 0.0 for e in energies)
    total = left + centre + right
    if total < _MIN_TOTAL_ENERGY:
        return 0.0
    return max(-1.0, min(1.0, strength * (right - left) / total))


def pan_gains(pan: float) -> tuple[float, float]:
    """Constant-power pan law: (left gain, right gain); pan -1 = left ear only, 0 = both at -3 dB."""
    pan = max(-1.0, min(1.0, float(pan)))
    angle = (pan + 1.0) * math.pi / 4.0
    return math.cos(angle), math.sin(angle)
