"""Automatic positive labels from the walker's speed (GONet, Hirose et al. 2018).

The paper's rule: if the walker moved continuously for ``window_s`` (2.4 s) at ``min_speed_mps``
(0.3 m/s) or faster, the frame in the middle of that interval is traversable. The camera saw
the way ahead and the walker then walked it. Every other frame stays unlabelled (not
negative: a stop does not mean an obstacle) unless a person labelled it by hand.

A frame is labelled for the whole warning horizon (:mod:`walkaid.horizon`), so the rule must
certify that much: with ``horizon_m`` given, the walker must also have gone on, moving
continuously, until it had walked ``horizon_m`` straight ahead, its dead-reckoned path (speed
and yaw rate) staying within ``lane_m`` of the line it faced. A walk that turned away before the
horizon, or stopped short of it, certifies nothing about the way it faced.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from walkaid.data.walk import LabelRow, labels_to_rows, open_walk
from walkaid.data.walk_writer import write_labels
from walkaid.errors import UserError
from walkaid.horizon import HORIZON_M, truth_traversable

WINDOW_S = 2.4
MIN_SPEED_MPS = 0.3
# How far the dead-reckoned path may stray sideways from the line faced and still certify it (m).
LANE_M = 0.15
# Comparisons of times read from CSV: a frame exactly 1.2 s away counts as inside the window.
_EPS_S = 1e-6


def check_speed_rule(window_s: float, min_speed_mps: float) -> None:
    """The speed rule's window and speed, or one line saying what is allowed (NaN included)."""
    if not 0 < window_s <= 60:
        raise UserError(f"--window-s must be > 0 and at most 60 s, got {window_s:g}")
    if not 0 <= min_speed_mps <= 5:
        raise UserError(f"--min-speed-mps must be 0 to 5 m/s, got {min_speed_mps:g}")


def auto_positive(
    t_s: np.ndarray,
    speed_mps: np.ndarray,
    window_s: float = WINDOW_S,
    min_speed_mps: float = MIN_SPEED_MPS,
    max_gap_s: float | None = None,
) -> np.ndarray:
    """bool (N,): frame i is positive when the walker moved continuously around it.

    Frame i at time t is positive when (a) the recording covers [t - window_s/2, t + window_s/2]
    (so frames within half a window of either end of the walk never are), (b) every sample in
    that closed interval has ``speed >= min_speed_mps``, and (c) no two neighbouring samples
    in it, nor a sample and the interval's ends, are more than ``max_gap_s`` apart (a telemetry
    dropout is not "continuous"). ``max_gap_s`` defaults to 1.5x the median frame interval.
    A pure function of the two arrays.
    """
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    if t.shape != v.shape or t.ndim != 1:
        raise ValueError(f"t_s and speed_mps must be 1-D of equal length, got {t.shape} and {v.shape}")
    n = len(t)
    if n == 0:
        return np.zeros(0, bool)
    if np.any(np.diff(t) <= 0):
        raise ValueError("t_s must be strictly increasing")
    half = window_s / 2
    steps = np.diff(t)
    if max_gap_s is None:
        max_gap_s = 1.5 * float(np.median(steps)) if n > 1 else np.inf
    lo = np.searchsorted(t, t - half - _EPS_S, side="left")  # first sample in the window
    hi = np.searchsorted(t, t + half + _EPS_S, side="right")  # one past the last
    covered = (t[0] <= t - half + _EPS_S) & (t[-1] >= t + half - _EPS_S)
    slow_before = np.concatenate([[0], np.cumsum(~(v >= min_speed_mps))])  # NaN speed counts as slow
    all_fast = slow_before[hi] - slow_before[lo] == 0
    # Big gaps between samples lo..hi-1 are steps lo..hi-2.
    gap_before = np.concatenate([[0], np.cumsum(steps > max_gap_s + _EPS_S)])
    no_inner_gap = gap_before[np.maximum(hi - 1, lo)] - gap_before[lo] == 0
    last = np.clip(hi - 1, 0, n - 1)
    edges_close = (t[lo.clip(max=n - 1)] - (t - half) <= max_gap_s + _EPS_S) & ((t + half) - t[last] <= max_gap_s + _EPS_S)
    return covered & all_fast & no_inner_gap & edges_close


def certifies_horizon(
    t_s: np.ndarray,
    speed_mps: np.ndarray,
    yaw_rate_rps: np.ndarray,
    horizon_m: float,
    min_speed_mps: float = MIN_SPEED_MPS,
    lane_m: float = LANE_M,
    max_gap_s: float | None = None,
) -> np.ndarray:
    """bool (N,): from frame i on, the walker walked ``horizon_m`` straight ahead without stopping.

    Dead reckoning from the telemetry (speed and yaw rate held over each frame interval) in the
    frame of frame i: forward must reach ``horizon_m`` while every sample moves at
    ``min_speed_mps`` or more, no interval is longer than ``max_gap_s`` (default 1.5x the median)
    and the sideways offset stays within ``lane_m``. NaN telemetry certifies nothing.
    """
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    w = np.asarray(yaw_rate_rps, dtype=np.float64)
    n = len(t)
    out = np.zeros(n, bool)
    if n < 2:
        return out
    dt = np.diff(t)
    if max_gap_s is None:
        max_gap_s = 1.5 * float(np.median(dt))
    # Per interval k (sample k to k+1): heading change, and the step in the walk's own frame.
    heading = np.concatenate([[0.0], np.cumsum(np.nan_to_num(w[:-1]) * dt)])
    mid = heading[:-1] + np.nan_to_num(w[:-1]) * dt / 2
    step = np.nan_to_num(v[:-1]) * dt
    x = np.concatenate([[0.0], np.cumsum(step * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(step * np.sin(mid))])
    moving = (v >= min_speed_mps) & np.isfinite(w)  # NaN speed counts as not moving
    for i in range(n - 1):
        c, s = np.cos(heading[i]), np.sin(heading[i])
        for j in range(i + 1, n):
            if not moving[j - 1] or dt[j - 1] > max_gap_s + _EPS_S:
                break
            dx, dy = x[j] - x[i], y[j] - y[i]
            if abs(-dx * s + dy * c) > lane_m:
                break
            if dx * c + dy * s >= horizon_m:
                out[i] = True
                break
    return out


def speed_rule(telemetry: np.ndarray, window_s: float = WINDOW_S, min_speed_mps: float = MIN_SPEED_MPS,
               horizon_m: float | None = HORIZON_M) -> np.ndarray:
    """bool (N,) automatic positives of a walk's telemetry: the paper's rule, certified to ``horizon_m``.

    ``horizon_m`` None is the paper's rule alone.
    """
    positive = auto_positive(telemetry["t_s"], telemetry["speed_mps"], window_s, min_speed_mps)
    if horizon_m is not None:
        positive &= certifies_horizon(telemetry["t_s"], telemetry["speed_mps"], telemetry["yaw_rate_rps"], horizon_m,
                                      min_speed_mps)
    return positive


def blocked_share(positive: np.ndarray, traversable: np.ndarray) -> float | None:
    """The share of automatic positives that the truth (1 / 0, -1 unknown) calls not traversable."""
    known = positive & (traversable >= 0)
    return float(np.mean(traversable[known] == 0)) if known.any() else None


def certified_share(positive: np.ndarray, traversable: np.ndarray) -> float | None:
    """The share of the truly traversable frames that the rule certifies (its recall; certifying none scores 0)."""
    free = traversable == 1
    return float(np.mean(positive[free])) if free.any() else None


@dataclass
class AnnotationReport:
    """What :func:`annotate_walk` wrote."""

    frames: int
    positive: int  # source=auto
    hand: int  # kept hand labels (they win over the rule)
    model: int  # kept model labels on frames the rule leaves unlabelled
    unlabelled: int
    labels_path: Path
    truth_blocked_share: float | None = None  # of the auto positives, where the walk has truth
    walk_blocked_share: float | None = None  # of all the frames with truth: what certifying every frame would give
    certified_share: float | None = None  # of the truly traversable frames, how many the rule certified


def annotate_walk(walk_dir: str | Path, window_s: float = WINDOW_S, min_speed_mps: float = MIN_SPEED_MPS,
                  horizon_m: float | None = HORIZON_M) -> AnnotationReport:
    """Rewrite the walk's labels.csv: rule positives (source=auto) plus the existing hand labels.

    Earlier auto rows are replaced; hand rows are kept and win; model rows are kept where the
    rule gives no label.
    """
    walk = open_walk(walk_dir)
    positive = speed_rule(walk.telemetry, window_s, min_speed_mps, horizon_m)
    old = labels_to_rows(walk.labels)
    hand = {r.frame: r for r in old if r.source == "hand"}
    model = {r.frame: r for r in old if r.source == "model" and not positive[r.frame] and r.frame not in hand}
    t_s = walk.telemetry["t_s"]
    auto = [LabelRow(int(i), float(t_s[i]), 1, "auto") for i in np.flatnonzero(positive) if int(i) not in hand]
    rows = list(hand.values()) + list(model.values()) + auto
    path = write_labels(walk.path, rows)
    return AnnotationReport(
        frames=len(walk), positive=len(auto), hand=len(hand), model=len(model),
        unlabelled=len(walk) - len(rows), labels_path=path,
        **({} if walk.truth is None else _against_truth(positive, truth_traversable(walk.truth, horizon_m or HORIZON_M))),
    )


def _against_truth(positive: np.ndarray, traversable: np.ndarray) -> dict:
    """How the rule's positives compare with the truth, beside what certifying every frame would give."""
    return {"truth_blocked_share": blocked_share(positive, traversable),
            "walk_blocked_share": blocked_share(np.ones(len(positive), bool), traversable),
            "certified_share": certified_share(positive, traversable)}
