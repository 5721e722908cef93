"""How well the aid warned: pure functions of the per-tick state and the simulator's truth.

The score asks what the wearer needs (:mod:`walkaid.horizon` derives the numbers) and is
state-based: what counts is whether the aid was UNSAFE (sounding its warning) when it mattered,
not when a sound started. The report, ``walkaid tune`` and ``walkaid evaluate warnings`` use
exactly these definitions:

- **blocked**: a truth row whose nearest obstacle in the walking corridor is within the
  horizon (``corridor_distance_m <= horizon_m``).
- an **encounter**: the walker crosses the ``critical_m`` (1 m) line of an obstacle in its
  corridor. The time of the crossing is interpolated between the two truth rows around it.
  A blocked run (consecutive blocked rows) holds one encounter, its first crossing, so standing
  at a hazard or turning away from it past a wall does not count twice; and one more for each
  other hazard (not a wall) whose line the walker reaches later in the same run, in the way
  from the first row of the run where it is the nearest obstacle (a box, then the stairs behind
  it). The rows name the nearest obstacle only, so while another is nearer they cannot show
  whether it is still in the way; the run being unbroken, it is taken to be (a hazard the
  nearest for one row early in the run, then hidden for long, counts from that row). An encounter that came into the way less than ``min_approach_s`` (2.5 s) before the
  crossing is **sudden** (a hazard that swung into the way as the walker turned): listed, not
  scored, since no aid could warn of it in time.
- **warned in time**: the state is UNSAFE at ``lead_s`` (1.5 s) before the crossing. The
  **lead** is the time from the start of that UNSAFE span, or from the start of the blocked
  run if the alarm began earlier, to the crossing: a warning cannot be earlier than the
  hazard's coming into the way. So an alarm that never stops has the longest lead there is,
  and the truth, through the hysteresis, that less the dwell (``dwell_enter_s``): like "warned",
  the lead rewards alarming whatever it costs, and is read beside the false alarms (the
  console, the report and tune print the references' leads beside the model's).
  An alarm carried over from an earlier hazard counts: the wearer was being warned.
- **walls** (``hazard_type`` ``dead_end``: a wall met head-on) are scored apart from hazards
  (objects, people, glass, drop-offs).
- **clear walking**: a tick at which nothing has been in the corridor within ``horizon_m +
  clear_margin_m`` for the last ``clear_grace_s``: 2 s, or longer where the hysteresis being scored
  holds an alarm longer than that after the way clears (:func:`definitions_for`: its exit dwell and
  two ticks), so that the truth never raises a false alarm. A **false alarm** is an unbroken
  spell of UNSAFE during clear walking, however the alarm began: an onset during clear walking,
  or an alarm still sounding when clear walking begins (the wearer hears it all the same). So an
  alarm that never stops raises one per stretch of clear walking, not none, and one that stops
  and starts again raises one per spell (a flickering aid can score more than "always UNSAFE"). They are rated per
  10 minutes of clear walking, and the share of clear-walking time spent UNSAFE is reported
  beside them. (Counting only the onsets during clear walking would let "always UNSAFE" score
  no false alarm at all.)
- **why a hazard was missed** (per missed encounter, from p at the ticks of its blocked run up
  to the crossing): ``unseen`` if p never fell below 0.5 (the model did not see it, even at the
  1 m line); ``late`` if p first fell below 0.5 after the check; ``not_held`` if it fell below
  0.5 before the check yet the state was not UNSAFE then (the dwell or the all-clear let it go).
  Unseen hazards are the model's to fix; late and not-held ones are where the operating point
  or the model's speed may help.
- **per frame**: ``p >= 0.5`` predicts traversable (:func:`walkaid.metrics.called_traversable`, the
  rule of training and evaluation too). The balanced
  accuracy (mean of the traversable and blocked recalls) leaves out frames whose corridor
  distance lies within ``ambiguous_band_m`` of the horizon. (The SAFE/UNSAFE state is not scored
  frame by frame: through the hysteresis it lags the truth by the dwells, so the truth itself
  scored 0.81-0.87 on it and a model could score above it; the state is scored by the warnings
  and false alarms above.)
- **where it sees** (``per_distance``): the frames called blocked (``p < 0.5``) per band of
  corridor distance (:data:`DISTANCE_BANDS_M`): the bands up to the horizon are blocked by the
  truth, the one beyond it (up to ``horizon_m + clear_margin_m``) and "farther or nothing" are
  not; and (``per_type``, ``frames`` and ``frames_called_blocked``) the blocked frames per type
  of what is in the corridor. A model that warns late or never shows here where it goes blind.

Under these definitions the truth itself (p = 1 when free, 0 when blocked) through the standard
hysteresis warns of every scored encounter with no false alarm, "always UNSAFE" raises a false
alarm in every stretch of clear walking and spends all clear time UNSAFE, and "never UNSAFE"
warns of nothing: ``walkaid evaluate warnings``, ``walkaid replay`` and ``walkaid tune`` print all
three beside the model, run through the same loop as the model
(:func:`walkaid.replay.recorded.reference_rows`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from walkaid.errors import UserError
from walkaid.metrics import accuracy, called_traversable, confusion, precision, ratio
from walkaid.horizon import (
    AMBIGUOUS_BAND_M, CLEAR_GRACE_S, CLEAR_MARGIN_M, CRITICAL_M, HORIZON_M, LEAD_S, MIN_APPROACH_S,
)

WALL_TYPES = ("dead_end",)
# Lower edges of the corridor-distance bands of ``per_distance``, metres: 0-1, 1-2, 2-3, 3-4,
# 4 to the horizon (blocked by the truth), the horizon to horizon + clear margin (not blocked),
# then farther or nothing in the corridor.
DISTANCE_BANDS_M = (0.0, 1.0, 2.0, 3.0, 4.0)
FEW_CLEAR_MIN = 5.0  # under this much clear walking in all, a false-alarm rate says little (one alarm is 2 per 10 min)
MISSED_BECAUSE = ("unseen", "late", "not_held")
_EPS_S = 1e-6


@dataclass(frozen=True)
class Definitions:
    """The numbers the score is defined by (metres and seconds); the defaults are the wearer's."""

    horizon_m: float = HORIZON_M
    critical_m: float = CRITICAL_M
    lead_s: float = LEAD_S
    min_approach_s: float = MIN_APPROACH_S
    clear_margin_m: float = CLEAR_MARGIN_M
    clear_grace_s: float = CLEAR_GRACE_S
    ambiguous_band_m: float = AMBIGUOUS_BAND_M


def definitions_for(dwell_exit_s: float, inference_hz: float) -> Definitions:
    """The definitions for an aid whose hysteresis ends an alarm once p has stayed high for ``dwell_exit_s``,
    judged at ``inference_hz``: clear walking begins no sooner than the truth itself, through that hysteresis,
    says all-clear (up to two ticks more than the dwell after the way clears: one to see it, one to reach the
    dwell), so the oracle never raises a false alarm. At the presets' 1 s and 3 Hz: the usual 2 s."""
    return Definitions(clear_grace_s=max(CLEAR_GRACE_S, dwell_exit_s + 2.0 / inference_hz))


@dataclass(frozen=True)
class Encounter:
    """One approach to one obstacle, from the truth rows: the blocked run that ends at its 1 m line."""

    hazard_id: str
    hazard_type: str
    wall: bool
    blocked_since_t_s: float  # the start of the blocked run (of a hazard reached later in it: its first row as the nearest)
    crossing_t_s: float  # when the walker crossed the critical line
    sudden: bool


@dataclass(frozen=True)
class EncounterScore:
    encounter: Encounter
    warned: bool
    check_t_s: float  # lead_s before the crossing: when the state must be UNSAFE
    unsafe_since_t_s: float | None  # start of the UNSAFE span in force then
    lead_s: float | None
    missed_because: str | None = None  # of MISSED_BECAUSE when missed and p was given, else None

    def to_dict(self) -> dict:
        return {**asdict(self.encounter), "check_t_s": self.check_t_s, "warned": self.warned,
                "unsafe_since_t_s": self.unsafe_since_t_s, "lead_s": self.lead_s, "missed_because": self.missed_because}


def corridor_distance(truth: np.ndarray) -> np.ndarray:
    """Metres to the nearest obstacle in the corridor per truth row (NaN: nothing that near).

    Truth written before the warning horizon has no such column; it cannot be scored.
    """
    d = truth["corridor_distance_m"].astype(np.float64)
    if len(truth) and np.isnan(d).all() and np.any(truth["traversable"] == 0):
        raise UserError("truth.csv has no corridor_distance_m: it predates the warning horizon; simulate the walk again")
    return d


def frame_intervals_s(t_s: np.ndarray) -> np.ndarray:
    """Seconds each row stands for: the gap to the next row (the last row gets the median gap)."""
    t_s = np.asarray(t_s, dtype=np.float64)
    if len(t_s) < 2:
        return np.zeros(len(t_s))
    gaps = np.diff(t_s)
    return np.append(gaps, np.median(gaps))


def truth_at_ticks(truth: np.ndarray, tick_frame: np.ndarray) -> np.ndarray:
    """Row index into ``truth`` for each tick's frame, -1 where the tick had no frame or no row."""
    tick_frame = np.asarray(tick_frame, dtype=np.int64)
    if not len(truth):
        return np.full(len(tick_frame), -1)
    order = np.argsort(truth["frame"], kind="stable")
    frames = truth["frame"][order]
    pos = np.clip(np.searchsorted(frames, tick_frame), 0, len(frames) - 1)
    found = (tick_frame >= 0) & (frames[pos] == tick_frame)
    return np.where(found, order[pos], -1)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index pairs of the runs of True in ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def find_encounters(truth: np.ndarray, d: Definitions = Definitions()) -> list[Encounter]:
    """The encounters of a walk (see the module docstring), in time order."""
    t_s = truth["t_s"].astype(np.float64)
    distance = corridor_distance(truth)
    blocked = distance <= d.horizon_m
    near = distance <= d.critical_m
    ids, types = truth["hazard_id"].astype(str), truth["hazard_type"].astype(str)
    encounters = []

    def encounter(i: int, since: int) -> Encounter:
        t_cross = float(t_s[i])
        if i > 0 and not near[i - 1] and np.isfinite(distance[i - 1]) and distance[i - 1] > distance[i]:
            # Linear between the row before (farther than the line) and this one.
            share = (distance[i - 1] - d.critical_m) / (distance[i - 1] - distance[i])
            t_cross = float(t_s[i - 1] + share * (t_s[i] - t_s[i - 1]))
        return Encounter(hazard_id=ids[i], hazard_type=types[i], wall=types[i] in WALL_TYPES,
                         blocked_since_t_s=float(t_s[since]), crossing_t_s=t_cross,
                         sudden=t_cross - float(t_s[since]) + _EPS_S < d.min_approach_s)

    for start, stop in _runs(blocked):
        first = next((i for i in range(start, stop) if near[i] and (i == 0 or not near[i - 1])), None)
        if first is None:
            continue
        encounters.append(encounter(first, start))
        counted = {ids[first]}
        for i in range(first + 1, stop):  # another hazard reached within the same run: in the way since it was nearest
            if near[i] and ids[i] not in counted and types[i] not in WALL_TYPES:
                counted.add(ids[i])
                encounters.append(encounter(i, next(j for j in range(start, i + 1) if ids[j] == ids[i])))
    return sorted(encounters, key=lambda e: e.crossing_t_s)


def unsafe_spans(t_s: np.ndarray, unsafe: np.ndarray) -> list[tuple[float, float]]:
    """[start, end) walk times of the UNSAFE spans; the state holds from a tick to the next."""
    t_s = np.asarray(t_s, dtype=np.float64)
    step = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.0
    return [(float(t_s[a]), float(t_s[b]) if b < len(t_s) else float(t_s[-1] + step))
            for a, b in _runs(np.asarray(unsafe, bool))]


def score_encounters(encounters: list[Encounter], t_s: np.ndarray, unsafe: np.ndarray,
                     d: Definitions = Definitions(), p: np.ndarray | None = None) -> list[EncounterScore]:
    """Whether the state was UNSAFE ``lead_s`` before each crossing, and since when; with ``p``
    (per tick), why each missed one was missed (:func:`missed_because`)."""
    spans = unsafe_spans(t_s, unsafe)
    scores = []
    for e in encounters:
        check = e.crossing_t_s - d.lead_s
        span = next((s for s in spans if s[0] - _EPS_S <= check < s[1] - _EPS_S), None)
        if span is None:
            why = None if p is None else missed_because(e, check, t_s, p)
            scores.append(EncounterScore(e, False, check, None, None, why))
        else:
            scores.append(EncounterScore(e, True, check, span[0], e.crossing_t_s - max(span[0], e.blocked_since_t_s)))
    return scores


def missed_because(e: Encounter, check_t_s: float, t_s: np.ndarray, p: np.ndarray) -> str:
    """``unseen``, ``late`` or ``not_held`` (see the module docstring) for a missed encounter."""
    t_s, p = np.asarray(t_s, np.float64), np.asarray(p, np.float64)
    during = (t_s >= e.blocked_since_t_s - _EPS_S) & (t_s <= e.crossing_t_s + _EPS_S)
    low = t_s[during & (p < 0.5)]  # NaN (no inference) is never low
    if not len(low):
        return "unseen"
    return "late" if low[0] > check_t_s + _EPS_S else "not_held"


def clear_walking(truth: np.ndarray, tick_t_s: np.ndarray, d: Definitions = Definitions(),
                  history_clear: bool = False) -> np.ndarray:
    """bool per tick: nothing in the corridor within horizon + margin for the last ``clear_grace_s``.

    The walk's first ``clear_grace_s`` have no such history and are not clear walking to the score;
    ``history_clear`` counts them clear when nothing was in the way in them (adapt asks what was in
    the way, not what the score can judge)."""
    t_s = truth["t_s"].astype(np.float64)
    tick_t_s = np.asarray(tick_t_s, dtype=np.float64)
    if not len(t_s):
        return np.zeros(len(tick_t_s), bool)
    busy_t = t_s[corridor_distance(truth) <= d.horizon_m + d.clear_margin_m]
    inside = (tick_t_s >= t_s[0] - _EPS_S) & (tick_t_s <= t_s[-1] + _EPS_S)
    return inside & quiet_for(busy_t, tick_t_s, d.clear_grace_s, since_t_s=-np.inf if history_clear else float(t_s[0]))


def quiet_for(busy_t_s: np.ndarray, tick_t_s: np.ndarray, grace_s: float, since_t_s: float = -np.inf) -> np.ndarray:
    """bool per tick: no ``busy_t_s`` (sorted) at or before it for the last ``grace_s``; before the
    first busy time, counted from ``since_t_s``."""
    busy_t_s, tick_t_s = np.asarray(busy_t_s, np.float64), np.asarray(tick_t_s, np.float64)
    k = np.searchsorted(busy_t_s, tick_t_s + _EPS_S, side="right") - 1
    last_busy = np.where(k >= 0, busy_t_s[np.maximum(k, 0)] if len(busy_t_s) else since_t_s, since_t_s)
    return tick_t_s - last_busy + _EPS_S >= grace_s


def false_alarm_starts(unsafe: np.ndarray, clear: np.ndarray) -> np.ndarray:
    """bool per tick: where a false alarm begins. Each unbroken run of ``clear`` ticks spent UNSAFE is one,
    however the alarm began (an onset there, or an alarm still sounding when clear walking begins)."""
    alarmed = np.asarray(unsafe, bool) & np.asarray(clear, bool)
    return alarmed & ~np.concatenate([[False], alarmed[:-1]])


def frame_scores(p: np.ndarray, traversable: np.ndarray, in_band: np.ndarray | None = None) -> dict:
    """Per-frame scores of ``p >= 0.5`` (see the module docstring).

    ``in_band`` marks frames left out of the balanced accuracy. NaN where nothing is counted.
    """
    p = np.asarray(p, dtype=np.float64)
    truth = np.asarray(traversable).astype(bool)
    scored = np.isfinite(p)
    kept = scored & ~(np.zeros(len(p), bool) if in_band is None else np.asarray(in_band, bool))
    every = confusion(called_traversable(p[scored]), truth[scored])
    outside_band = confusion(called_traversable(p[kept]), truth[kept])
    counts = {
        "traversable_frames": outside_band["tp"] + outside_band["fn"], "traversable_right": outside_band["tp"],
        "blocked_frames": outside_band["tn"] + outside_band["fp"], "blocked_right": outside_band["tn"],
    }
    return {
        "frames": int(len(truth)),
        "accuracy": _nan_for_none(accuracy(every)),
        **recalls(counts),
        **counts,
        "precision": _nan_for_none(precision(every)),
    }


def _band_edges(d: Definitions) -> list[float]:
    """Lower edges of the bands: DISTANCE_BANDS_M below the horizon, the horizon, horizon + clear margin."""
    return [b for b in DISTANCE_BANDS_M if b < d.horizon_m] + [d.horizon_m, d.horizon_m + d.clear_margin_m]


def distance_bands(d: Definitions = Definitions()) -> list[str]:
    """The names of the ``per_distance`` bands, nearest first (the first :func:`blocked_bands` are within the horizon)."""
    edges = _band_edges(d)
    return [f"{lo:g}-{hi:g} m" for lo, hi in zip(edges[:-1], edges[1:])] + [f"over {edges[-1]:g} m or nothing"]


def blocked_bands(d: Definitions = Definitions()) -> int:
    """How many of the :func:`distance_bands`, nearest first, the truth calls blocked."""
    return len(_band_edges(d)) - 2


def called_blocked_by_distance(p: np.ndarray, distance_m: np.ndarray, d: Definitions = Definitions()) -> dict[str, dict]:
    """Per band of corridor distance, metres (NaN: nothing in the corridor), the frames and those with p < 0.5.

    A band's upper edge belongs to it (the truth calls ``distance_m <= horizon_m`` blocked).
    """
    p, distance_m = np.asarray(p, np.float64), np.asarray(distance_m, np.float64)
    scored = np.isfinite(p)
    edges = np.array(_band_edges(d))
    band = np.where(np.isnan(distance_m), len(edges) - 1, np.clip(np.searchsorted(edges, distance_m, side="left") - 1, 0, len(edges) - 1))
    out = {}
    for k, name in enumerate(distance_bands(d)):
        at = scored & (band == k)
        out[name] = {"frames": int(at.sum()), "called_blocked": int(np.sum(~called_traversable(p[at])))}
    return _with_fractions(out)


def _with_fractions(bands: dict[str, dict]) -> dict[str, dict]:
    return {name: {**c, "called_blocked_fraction": ratio(c["called_blocked"], c["frames"])} for name, c in bands.items()}


def _nan_for_none(value: float | None) -> float:
    return math.nan if value is None else value


def recalls(counts: dict) -> dict:
    """Both classes' recalls and their mean (balanced accuracy) from the counts of :func:`frame_scores`.

    Unlike :func:`walkaid.metrics.balanced_accuracy`, which averages the classes present, the
    mean is NaN when a class is absent: a walk with no blocked frame says nothing of blocked recall.
    """
    free = _nan_for_none(ratio(counts["traversable_right"], counts["traversable_frames"]))
    blocked = _nan_for_none(ratio(counts["blocked_right"], counts["blocked_frames"]))
    return {"balanced_accuracy": (free + blocked) / 2, "traversable_recall": free, "blocked_recall": blocked}


def evaluate(*, t_s: np.ndarray, frame: np.ndarray, p: np.ndarray, unsafe: np.ndarray, truth: np.ndarray,
             definitions: Definitions = Definitions()) -> dict:
    """All the warning metrics from per-tick arrays (walk time, frame, p, UNSAFE) and the truth rows."""
    d = definitions
    t_s = np.asarray(t_s, dtype=np.float64)
    unsafe = np.asarray(unsafe).astype(bool)
    p = np.asarray(p, dtype=np.float64)
    distance = corridor_distance(truth)
    rows = truth_at_ticks(truth, frame)
    has_row = rows >= 0
    tick_distance = distance[rows[has_row]]
    per_frame = frame_scores(p[has_row], ~(tick_distance <= d.horizon_m),
                             in_band=np.abs(tick_distance - d.horizon_m) <= d.ambiguous_band_m)

    encounters = find_encounters(truth, d)
    scores = score_encounters([e for e in encounters if not e.sudden], t_s, unsafe, d, p)
    hazards = [s for s in scores if not s.encounter.wall]
    walls = [s for s in scores if s.encounter.wall]
    warned = [s for s in hazards if s.warned]

    clear = clear_walking(truth, t_s, d)
    intervals = frame_intervals_s(t_s)
    false_t_s = [float(t) for t in t_s[false_alarm_starts(unsafe, clear)]]
    clear_s = float(np.sum(intervals[clear]))
    per_type: dict[str, dict] = {}
    for s in scores:
        entry = per_type.setdefault(s.encounter.hazard_type, {"scored": 0, "warned": 0})
        entry["scored"] += 1
        entry["warned"] += int(s.warned)
    tick_p, tick_type = p[has_row], truth["hazard_type"][rows[has_row]]
    blocked = np.isfinite(tick_p) & (tick_distance <= d.horizon_m)
    for kind in np.unique(tick_type[blocked]):
        entry = per_type.setdefault(str(kind), {"scored": 0, "warned": 0})
        at = blocked & (tick_type == kind)
        entry["frames"], entry["frames_called_blocked"] = int(at.sum()), int(np.sum(tick_p[at] < 0.5))
    _type_fractions(per_type)
    return {
        "definitions": asdict(d),
        "per_frame": per_frame,
        "per_distance": called_blocked_by_distance(tick_p, tick_distance, d),
        "hazards_scored": len(hazards),
        "hazards_warned": len(warned),
        "hazards_missed": len(hazards) - len(warned),
        "warned_fraction": ratio(len(warned), len(hazards)),
        "lead_s_median": float(np.median([s.lead_s for s in warned])) if warned else None,
        "lead_s_min": float(min(s.lead_s for s in warned)) if warned else None,
        "walls_scored": len(walls),
        "walls_warned": sum(s.warned for s in walls),
        "walls_warned_fraction": ratio(sum(s.warned for s in walls), len(walls)),
        "clear_walking_s": clear_s,
        "clear_walking_min": clear_s / 60.0,
        "false_alarms": len(false_t_s),
        "false_alarm_t_s": false_t_s,
        "false_alarms_per_10min": len(false_t_s) / clear_s * 600.0 if clear_s > 0 else None,
        "clear_time_unsafe_fraction": float(np.sum(intervals[clear & unsafe]) / clear_s) if clear_s > 0 else None,
        "per_type": dict(sorted(per_type.items())),
        "missed_because": {why: sum(s.missed_because == why for s in hazards if not s.warned) for why in MISSED_BECAUSE},
        "encounters": [s.to_dict() for s in scores],
        "missed": [s.to_dict() for s in hazards if not s.warned],
        "sudden": [asdict(e) for e in encounters if e.sudden],
    }


REFERENCES = {"oracle": "oracle (truth as p)", "always_unsafe": "always UNSAFE (p = 0)", "never_unsafe": "never UNSAFE (p = 1)"}


def _type_fractions(per_type: dict[str, dict]) -> None:
    for entry in per_type.values():
        entry["warned_fraction"] = ratio(entry["warned"], entry["scored"])
        entry.setdefault("frames", 0)
        entry.setdefault("frames_called_blocked", 0)
        entry["frames_called_blocked_fraction"] = ratio(entry["frames_called_blocked"], entry["frames"])


def combine(results: list[dict]) -> dict:
    """Sum the counts of several walks' :func:`evaluate` results into one (same keys, pooled)."""
    hazards = sum(r["hazards_scored"] for r in results)
    warned = sum(r["hazards_warned"] for r in results)
    walls = sum(r["walls_scored"] for r in results)
    walls_warned = sum(r["walls_warned"] for r in results)
    clear_s = sum(r["clear_walking_s"] for r in results)
    false_alarms = sum(r["false_alarms"] for r in results)
    unsafe_s = sum((r["clear_time_unsafe_fraction"] or 0.0) * r["clear_walking_s"] for r in results)
    leads = [e["lead_s"] for r in results for e in r["encounters"] if e["warned"] and not e["wall"]]
    per_type: dict[str, dict] = {}
    for r in results:
        for kind, entry in r["per_type"].items():
            total = per_type.setdefault(kind, {"scored": 0, "warned": 0})
            for key in ("scored", "warned", "frames", "frames_called_blocked"):
                total[key] = total.get(key, 0) + entry.get(key, 0)
    _type_fractions(per_type)
    counts = {k: sum(r["per_frame"][k] for r in results)
              for k in ("traversable_frames", "traversable_right", "blocked_frames", "blocked_right")}
    bands = {name: {key: sum(r["per_distance"][name][key] for r in results) for key in ("frames", "called_blocked")}
             for name in (results[0]["per_distance"] if results else {})}
    return {
        "per_frame": {**recalls(counts), **counts},
        "per_distance": _with_fractions(bands),
        "hazards_scored": hazards, "hazards_warned": warned, "hazards_missed": hazards - warned,
        "warned_fraction": ratio(warned, hazards),
        "lead_s_median": float(np.median(leads)) if leads else None,
        "walls_scored": walls, "walls_warned": walls_warned, "walls_warned_fraction": ratio(walls_warned, walls),
        "clear_walking_s": clear_s, "clear_walking_min": clear_s / 60.0, "false_alarms": false_alarms,
        "false_alarms_per_10min": false_alarms / clear_s * 600.0 if clear_s > 0 else None,
        "clear_time_unsafe_fraction": unsafe_s / clear_s if clear_s > 0 else None,
        "per_type": dict(sorted(per_type.items())),
        "missed_because": {why: sum(r.get("missed_because", {}).get(why, 0) for r in results) for why in MISSED_BECAUSE},
    }
