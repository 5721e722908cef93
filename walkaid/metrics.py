"""Scores of traversability decisions, shared by training, evaluation and replay.

Traversable is the positive class (label 1; 0 = blocked). One decision rule,
:func:`called_traversable`: a probability at or above the threshold is called traversable, as
the live hysteresis treats ``p == t_enter`` (UNSAFE is entered only below it), so training, evaluation,
export checks, recordings and replay call a frame at exactly the threshold the same way. The
counting functions take decisions already made (``predicted``: called traversable; ``actual``:
is traversable) and count once with :func:`confusion`:

- accuracy = the share of frames called right;
- precision = of the frames called traversable, the share that are (the number that matters
  for safety: a blocked view called safe is the dangerous mistake);
- recall of a class = of its frames, the share called right; balanced accuracy = their mean
  over the classes present;
- :func:`rank_auc` = how well a score ranks one set above another, whatever the threshold.

A ratio with nothing to divide by is ``None``.
"""

from __future__ import annotations

import numpy as np


def confusion(predicted, actual) -> dict[str, int]:
    """Counts with traversable as the positive class: tp, fn (traversable frames), tn, fp (blocked frames)."""
    predicted, actual = np.asarray(predicted, bool).ravel(), np.asarray(actual, bool).ravel()
    if predicted.shape != actual.shape:
        raise ValueError(f"{len(predicted)} predictions but {len(actual)} labels")
    return {"tp": int((predicted & actual).sum()), "fn": int((~predicted & actual).sum()),
            "tn": int((~predicted & ~actual).sum()), "fp": int((predicted & ~actual).sum())}


DECISION_THRESHOLD = 0.5  # the probability at which a single-threshold decision is made


def called_traversable(p, threshold: float = DECISION_THRESHOLD):
    """The one decision rule: traversable when ``p >= threshold`` (bool, or a bool array for an array)."""
    return np.asarray(p, np.float64) >= threshold


def confusion_at(p, labels, threshold: float = DECISION_THRESHOLD) -> dict[str, int]:
    """:func:`confusion` of :func:`called_traversable` at ``threshold``, against ``labels > 0.5``."""
    p, labels = np.asarray(p, np.float64).ravel(), np.asarray(labels).ravel()
    if p.shape != labels.shape:
        raise ValueError(f"{len(p)} predictions but {len(labels)} labels")
    return confusion(called_traversable(p, threshold), labels > 0.5)


def ratio(part: int, whole: int) -> float | None:
    return part / whole if whole else None


def accuracy(counts: dict[str, int]) -> float | None:
    return ratio(counts["tp"] + counts["tn"], sum(counts.values()))


def precision(counts: dict[str, int]) -> float | None:
    """Of the frames called traversable, the share that are (None when none is called traversable)."""
    return ratio(counts["tp"], counts["tp"] + counts["fp"])


def recalls(counts: dict[str, int]) -> dict[int, float | None]:
    """{1: recall of traversable frames, 0: recall of blocked frames}; None for an absent class."""
    return {1: ratio(counts["tp"], counts["tp"] + counts["fn"]), 0: ratio(counts["tn"], counts["tn"] + counts["fp"])}


def balanced_accuracy(counts: dict[str, int]) -> float | None:
    """Mean recall over the classes present (None without frames)."""
    present = [r for r in recalls(counts).values() if r is not None]
    return float(np.mean(present)) if present else None


def rank_auc(higher, lower) -> float:
    """P(a score drawn from ``higher`` exceeds one drawn from ``lower``), ties counted half.

    The Mann-Whitney rank statistic: 1 = every ``higher`` score above every ``lower`` one,
    0.5 = no ranking. Both sets must be non-empty.
    """
    higher, lower = np.asarray(higher, np.float64).ravel(), np.asarray(lower, np.float64).ravel()
    s = np.concatenate([higher, lower])
    ranks = np.empty(len(s))
    order = np.argsort(s, kind="mergesort")
    ranks[order] = np.arange(1, len(s) + 1)
    for value in np.unique(s):  # average ranks of ties
        tied = s == value
        ranks[tied] = ranks[tied].mean()
    n_higher, n_lower = len(higher), len(lower)
    return float((ranks[:n_higher].sum() - n_higher * (n_higher + 1) / 2) / (n_higher * n_lower))
