"""The shared decision metrics (walkaid/metrics.py) on hand-made decisions."""

import pytest

from walkaid import metrics


def test_counts_and_ratios_of_hand_made_decisions():
    #            called traversable      is traversable
    c = metrics.confusion([1, 1, 0, 1, 0, 0], [1, 1, 1, 0, 0, 0])
    assert c == {"tp": 2, "fn": 1, "tn": 2, "fp": 1}
    assert metrics.accuracy(c) == pytest.approx(4 / 6) and metrics.precision(c) == pytest.approx(2 / 3)
    assert metrics.recalls(c) == {1: pytest.approx(2 / 3), 0: pytest.approx(2 / 3)}
    assert metrics.confusion_at([0.9, 0.4, 0.2], [1, 1, 0], threshold=0.5) == {"tp": 1, "fn": 1, "tn": 1, "fp": 0}


def test_a_frame_at_the_threshold_is_traversable_for_every_scorer_and_the_hysteresis():
    """One decision rule: training, evaluation, replay and the export check call p == threshold
    traversable, as the hysteresis does (it enters UNSAFE only below t_enter)."""
    import numpy as np
    import torch

    from walkaid.evaluate import metrics as evaluate_metrics
    from walkaid.export.verify import compare
    from walkaid.replay.metrics import frame_scores
    from walkaid.runtime.hysteresis import Hysteresis, HysteresisSettings, Safety
    from walkaid.train.classifier import accuracy

    p, y = np.array([0.5, 0.5, 0.3]), np.array([1, 1, 0])
    assert bool(metrics.called_traversable(0.5)) and not bool(metrics.called_traversable(np.nextafter(0.5, 0)))
    assert metrics.confusion_at(p, y) == {"tp": 2, "fn": 0, "tn": 1, "fp": 0}
    assert accuracy(p, y, 0.5) == 1.0
    assert evaluate_metrics.balanced_accuracy(p, y) == 1.0
    assert frame_scores(p, y.astype(bool))["balanced_accuracy"] == 1.0
    at, below = torch.tensor([0.5]), torch.tensor([0.4999])
    assert compare((at, at), (torch.tensor([0.7]), at)).decision_flips == 0
    assert compare((at, at), (below, at)).decision_flips == 1
    h = Hysteresis(HysteresisSettings(t_enter=0.5, t_exit=0.6, dwell_enter_s=0.0, dwell_exit_s=0.0))
    assert all(h.update(0.5, t) == Safety.SAFE for t in (0.0, 1.0, 2.0))
    assert h.update(0.4999, 3.0) == Safety.UNSAFE


def test_an_absent_class_or_nothing_called_is_none_not_zero():
    c = metrics.confusion([0, 0], [1, 1])
    assert metrics.precision(c) is None and metrics.recalls(c) == {1: 0.0, 0: None}
    assert metrics.balanced_accuracy(c) == 0.0  # the mean over the classes present
    assert metrics.accuracy(metrics.confusion([], [])) is None


def test_rank_auc_counts_ties_half_and_is_symmetric():
    assert metrics.rank_auc([3, 4], [1, 2]) == 1.0 and metrics.rank_auc([1, 2], [3, 4]) == 0.0
    assert metrics.rank_auc([1, 2], [2, 1]) == 0.5
    assert metrics.rank_auc([2, 5], [2, 1]) == pytest.approx(0.875)  # 5 beats both, 2 beats 1 and ties 2
    assert metrics.rank_auc([2, 5], [2, 1]) + metrics.rank_auc([2, 1], [2, 5]) == pytest.approx(1.0)


def test_mismatched_lengths_are_refused():
    with pytest.raises(ValueError, match="3 predictions but 2 labels"):
        metrics.confusion([1, 0, 1], [1, 0])
