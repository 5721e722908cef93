"""The warning horizon: how far ahead the way must be free for a frame to count as traversable.

One number ties together what the simulator's truth calls "not traversable", what the dataset
labels say, what the speed rule certifies and what the warning score asks of the aid. It is
derived from what the wearer needs, not chosen to suit the model:

- the wearer must be warned (the aid in its UNSAFE state) ``LEAD_S`` = 1.5 s before they are
  within ``CRITICAL_M`` = 1 m of a hazard: time to hear the sound, understand it and stop;
- the aid itself needs ``LATENCY_S`` = 1.0 s to get there after the hazard first shows: up to one
  frame interval at 3 Hz (0.33 s), the standard preset's ``dwell_enter_s`` (0.6 s), inference and
  the start of the sound (a few tens of ms);
- the walker goes at up to ``WALK_SPEED_MPS`` = 1.4 m/s, the top of a steady indoor pace with a
  cane (the simulated wearer walks at 1.0-1.4 m/s).

So a hazard must be judged "in the way" from::

    HORIZON_M = CRITICAL_M + WALK_SPEED_MPS * (LEAD_S + LATENCY_S) = 1.0 + 1.4 * 2.5 = 4.5 m

and ``MIN_APPROACH_S`` = LEAD_S + LATENCY_S = 2.5 s is the least time a hazard must have been in
the way within the horizon before the 1 m line for any aid to be able to warn of it in time:
an encounter shorter than that is *sudden* (listed, not scored). At 1.2 m/s the horizon is
reached 2.9 s before the 1 m line, at 1.4 m/s 2.5 s.

The walking corridor is ``CORRIDOR_WIDTH_M`` = 0.8 m wide (shoulders 0.6 m plus a margin), along
the walker's heading. Per-frame scores leave out frames whose nearest obstacle in the corridor
lies within ``AMBIGUOUS_BAND_M`` of the horizon: there, a step either way changes the label.
*Clear walking* is time when nothing has been in the corridor within ``HORIZON_M +
CLEAR_MARGIN_M`` for ``CLEAR_GRACE_S`` (or for as long as the hysteresis scored takes to say all-clear
once the way is clear, when that is longer: ``walkaid.replay.metrics.definitions_for``): an alarm
there is false by any reading.
"""

from __future__ import annotations

import numpy as np

CRITICAL_M = 1.0
LEAD_S = 1.5
LATENCY_S = 1.0
WALK_SPEED_MPS = 1.4
HORIZON_M = CRITICAL_M + WALK_SPEED_MPS * (LEAD_S + LATENCY_S)
MIN_APPROACH_S = LEAD_S + LATENCY_S
HORIZON_RANGE_M = (0.5, 8.0)  # what `walkaid simulate --horizon` and `walkaid annotate --horizon` accept

CORRIDOR_WIDTH_M = 0.8
AMBIGUOUS_BAND_M = 0.25
CLEAR_MARGIN_M = 1.0
CLEAR_GRACE_S = 2.0
# How far ahead truth.csv reports the corridor's nearest obstacle (beyond the clear-walking margin).
CORRIDOR_LOOKAHEAD_M = 8.0


def traversable_at(corridor_distance_m, horizon_m: float = HORIZON_M) -> np.ndarray:
    """True where nothing is in the corridor within ``horizon_m``; a NaN distance is nothing ahead."""
    return ~(np.asarray(corridor_distance_m, dtype=np.float64) <= horizon_m)


def truth_traversable(truth: np.ndarray, horizon_m: float = HORIZON_M) -> np.ndarray:
    """int8 (N,) 1 traversable / 0 not, per row of a walk's truth, for ``horizon_m``.

    From ``corridor_distance_m`` where the walk has it; a walk simulated before the horizon has
    only the ``traversable`` column, which is returned as it is.
    """
    distance = truth["corridor_distance_m"].astype(np.float64)
    if len(truth) and np.isnan(distance).all():
        return truth["traversable"].astype(np.int8)
    return traversable_at(distance, horizon_m).astype(np.int8)
