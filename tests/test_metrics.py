"""The shared decision metrics (walkaid/metrics.py) on hand-made decisions."""

import pytest

from walkaid import metrics


def test_counts_and_ratios_of_hand_made_decisions():
    #            called traversable      is traversable
    c = metrics.confusion([1, 1, 0, 1, 0, 0], [1, 1, 1, 0, 0, 0])
    assert c == {"tp": 2, "fn": 1, "tn": 2, "fp": 1}
    assert metrics.accuracy(c) == pytest.approx(4 / 6) and metrics.precision(c) == pytest.approx(2 / 3)
    assert metrics.recalls(c) == {1: pytest.approx(2 / 3), 0: pytest.approx(2 / 3)}
    assert metrics.confusion_at([0.9, 0.5, 0.2], [1, 1, 0], threshold=0.5) == {"tp": 1, "fn": 1, "tn": 1, "fp": 0}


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
