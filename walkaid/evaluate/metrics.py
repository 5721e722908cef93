"""Scores of binary traversability predictions, threshold choice, speed and size of a model.

The counting and the decision rule are :mod:`walkaid.metrics` (shared with training and
replay); here the predictions are probabilities thresholded at ``p >= threshold``.

Labels are 1 = traversable, 0 = untraversable (blocked), as in the dataset. ``p`` is the
predicted traversable probability (or any score that is higher for traversable views);
a frame is predicted traversable when ``p >= threshold`` (:func:`walkaid.metrics.called_traversable`).

- positive accuracy = recall of traversable frames, negative accuracy = recall of blocked
  frames (the paper's Table III columns);
- precision = of the frames predicted traversable, the fraction that are traversable (the
  number that matters for safety: a blocked view called safe is the dangerous mistake);
- balanced accuracy = the mean of the per-class recalls of the classes present (for the real
  images, where environments are very imbalanced);
- ROC AUC = how well the score ranks traversable above blocked frames, whatever the threshold
  (tells a miscalibrated threshold from a score with no signal).
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from walkaid import metrics as shared


def _arrays(p, y) -> tuple[np.ndarray, np.ndarray]:
    p, y = np.asarray(p, np.float64).ravel(), np.asarray(y).ravel()
    if p.shape != y.shape:
        raise ValueError(f"{len(p)} predictions but {len(y)} labels")
    return p, y > 0.5


def confusion(p, y, threshold: float = 0.5) -> dict[str, int]:
    """Counts with traversable as the positive class: tp, fn (traversable), tn, fp (blocked)."""
    return shared.confusion_at(p, y, threshold)


def accuracy(p, y, threshold: float = 0.5) -> float | None:
    return shared.accuracy(confusion(p, y, threshold))


def precision(p, y, threshold: float = 0.5) -> float | None:
    """Of the frames predicted traversable, the fraction that are (None when none is predicted)."""
    return shared.precision(confusion(p, y, threshold))


def per_class_recall(p, y, threshold: float = 0.5) -> dict[int, float | None]:
    """{1: recall of traversable frames, 0: recall of blocked frames}; None for an absent class."""
    return shared.recalls(confusion(p, y, threshold))


def balanced_accuracy(p, y, threshold: float = 0.5) -> float | None:
    """Mean recall over the classes present (None without labels)."""
    return shared.balanced_accuracy(confusion(p, y, threshold))


def roc_auc(p, y) -> float | None:
    """P(a traversable frame scores higher than a blocked one), ties half: threshold-free.

    None when a class is missing (:func:`walkaid.metrics.rank_auc`).
    """
    p, truth = _arrays(p, y)
    if truth.all() or not truth.any():
        return None
    return shared.rank_auc(p[truth], p[~truth])


def scores(p, y, threshold: float = 0.5) -> dict:
    """Every number of one prediction set, for a results table."""
    recall = per_class_recall(p, y, threshold)
    return {"frames": int(len(np.asarray(y))), "positive": int((np.asarray(y) > 0.5).sum()),
            "accuracy": accuracy(p, y, threshold), "balanced_accuracy": balanced_accuracy(p, y, threshold),
            "positive_accuracy": recall[1], "negative_accuracy": recall[0],
            "precision": precision(p, y, threshold), "auc": roc_auc(p, y), "threshold": float(threshold),
            **confusion(p, y, threshold)}


def reference_rows(y, threshold: float = 0.5) -> list[dict]:
    """The floors (always traversable, always blocked) and the ceiling (the truth), scored like any method."""
    truth = np.asarray(y, np.float64)
    return [{"method": name, **scores(p, truth, threshold)}
            for name, p in (("always traversable (floor)", np.ones(len(truth))), ("always blocked (floor)", np.zeros(len(truth))),
                            ("the truth (ceiling)", truth))]


CRITERIA: dict[str, Callable] = {"accuracy": accuracy, "balanced_accuracy": balanced_accuracy}


def choose_threshold(p, y, criterion: str = "accuracy") -> float:
    """The threshold on ``p`` that maximises ``criterion`` on (validation) labels ``y``.

    Candidates are the midpoints between consecutive distinct scores plus one below the
    lowest and one above the highest. Among equally good candidates the middle one is taken,
    so the threshold sits inside the widest gap that gives the best score, not at its edge.
    """
    p, truth = _arrays(p, y)
    if not len(p):
        raise ValueError("choose_threshold needs at least one labelled example")
    score = CRITERIA[criterion]
    values = np.unique(p)
    candidates = np.concatenate([[values[0] - 1.0], (values[1:] + values[:-1]) / 2, [values[-1] + 1.0]])
    results = np.array([score(p, truth, t) for t in candidates])
    best = np.flatnonzero(results >= results.max() - 1e-12)
    return float(candidates[best[len(best) // 2]])


def anomaly_probability(error, threshold: float, scale: float | None = None) -> np.ndarray:
    """Reconstruction error -> a traversable 'probability' that crosses 0.5 at ``threshold``.

    Lets anomaly scores (high error = blocked) share the probability-based metrics above:
    ``sigmoid((threshold - error) / scale)``; ``scale`` defaults to the spread of the errors.
    """
    e = np.asarray(error, np.float64)
    scale = scale or (float(np.std(e)) or 1.0)
    return 1.0 / (1.0 + np.exp(-(threshold - e) / scale))


# --------------------------------------------------------------------------- speed and size


def frames_per_second(fn: Callable[[], object], *, frames: int = 20, warmup: int = 3) -> float:
    """Frames per second of ``fn`` (one frame per call): frames / the median time of one call.

    The median, not the mean: the cores are shared, and one slow call should not decide.
    """
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(frames):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1.0 / float(np.median(times))


def model_size(*modules) -> dict:
    """Parameters and megabytes (parameters + buffers, as stored in float32) of the modules together."""
    import torch

    seen, params, nbytes = set(), 0, 0
    for module in modules:
        for t in list(module.parameters()) + list(module.buffers()):
            if id(t) in seen:
                continue
            seen.add(id(t))
            nbytes += t.numel() * t.element_size()
            if isinstance(t, torch.nn.Parameter):
                params += t.numel()
    return {"params": int(params), "mb": round(nbytes / 2**20, 3)}
