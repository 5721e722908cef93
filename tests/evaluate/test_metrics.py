"""The metric functions on hand-made predictions."""

import numpy as np
import pytest
import torch

from walkaid.evaluate import metrics


P = [0.9, 0.8, 0.3, 0.6, 0.1, 0.2]
Y = [1, 1, 1, 0, 0, 0]


def test_confusion_accuracy_precision_recall_on_a_hand_made_set():
    assert metrics.confusion(P, Y) == {"tp": 2, "fn": 1, "tn": 2, "fp": 1}
    assert metrics.accuracy(P, Y) == pytest.approx(4 / 6)
    assert metrics.precision(P, Y) == pytest.approx(2 / 3)
    assert metrics.per_class_recall(P, Y) == {1: pytest.approx(2 / 3), 0: pytest.approx(2 / 3)}
    # a stricter threshold calls fewer frames traversable: precision up, traversable recall down
    assert metrics.precision(P, Y, 0.7) == 1.0 and metrics.per_class_recall(P, Y, 0.7)[1] == pytest.approx(2 / 3)
    assert metrics.per_class_recall(P, Y, 0.85) == {1: pytest.approx(1 / 3), 0: 1.0}


def test_balanced_accuracy_is_not_fooled_by_an_imbalanced_set():
    y = [1] * 9 + [0]
    always_safe = [0.9] * 10
    assert metrics.accuracy(always_safe, y) == pytest.approx(0.9)
    assert metrics.balanced_accuracy(always_safe, y) == pytest.approx(0.5)
    assert metrics.per_class_recall(always_safe, y) == {1: 1.0, 0: 0.0}


def test_missing_classes_give_none_not_a_number():
    assert metrics.per_class_recall([0.9, 0.2], [1, 1]) == {1: 0.5, 0: None}
    assert metrics.balanced_accuracy([0.9, 0.2], [1, 1]) == 0.5
    assert metrics.precision([0.1, 0.2], [1, 0]) is None  # nothing called traversable
    assert metrics.accuracy([], []) is None
    with pytest.raises(ValueError):
        metrics.accuracy([0.5], [1, 0])


def test_roc_auc_ranks_without_a_threshold():
    assert metrics.roc_auc([0.1, 0.2, 0.7, 0.9], [0, 0, 1, 1]) == 1.0
    assert metrics.roc_auc([0.9, 0.7, 0.2, 0.1], [0, 0, 1, 1]) == 0.0
    assert metrics.roc_auc([0.5, 0.5], [1, 0]) == 0.5  # a tie counts half
    assert metrics.roc_auc(P, Y) == pytest.approx(8 / 9)  # 8 of the 9 (traversable, blocked) pairs in order
    assert metrics.roc_auc([0.2, 0.3], [1, 1]) is None
    # all frames called blocked at 0.5, yet perfectly ranked: calibration, not signal, is what failed
    assert metrics.balanced_accuracy([0.1, 0.2, 0.3, 0.4], [0, 0, 1, 1]) == 0.5 and metrics.roc_auc([0.1, 0.2, 0.3, 0.4], [0, 0, 1, 1]) == 1.0


def test_scores_collects_every_number_consistently():
    s = metrics.scores(P, Y, 0.5)
    assert s["frames"] == 6 and s["positive"] == 3
    assert s["positive_accuracy"] == pytest.approx(2 / 3) and s["negative_accuracy"] == pytest.approx(2 / 3)
    assert s["tp"] + s["fn"] + s["tn"] + s["fp"] == 6


def test_choose_threshold_sits_in_the_gap_of_a_separable_set():
    t = metrics.choose_threshold([0.1, 0.2, 0.7, 0.9], [0, 0, 1, 1])
    assert 0.2 < t < 0.7
    assert metrics.accuracy([0.1, 0.2, 0.7, 0.9], [0, 0, 1, 1], t) == 1.0
    # reversed scores (e.g. an error that is high for traversable frames) cannot reach 100%
    assert metrics.accuracy([0.9, 0.7, 0.2, 0.1], [0, 0, 1, 1], metrics.choose_threshold([0.9, 0.7, 0.2, 0.1], [0, 0, 1, 1])) == 0.5


@pytest.mark.parametrize("criterion", ["accuracy", "balanced_accuracy"])
def test_choose_threshold_is_optimal_over_every_threshold(criterion):
    rng = np.random.default_rng(3)
    y = (rng.random(60) < 0.8).astype(int)  # imbalanced
    p = np.clip(0.5 * y + rng.normal(0.25, 0.2, 60), 0, 1)
    score = metrics.CRITERIA[criterion]
    chosen = score(p, y, metrics.choose_threshold(p, y, criterion))
    assert chosen >= max(score(p, y, t) for t in np.linspace(-0.1, 1.1, 241)) - 1e-12


def test_balanced_criterion_protects_the_minority_class():
    y = np.array([1] * 18 + [0] * 2)
    p = np.array([0.9] * 14 + [0.2, 0.25, 0.3, 0.35] + [0.4, 0.45])  # the two blocked frames sit among positives
    t_acc = metrics.choose_threshold(p, y, "accuracy")
    t_bal = metrics.choose_threshold(p, y, "balanced_accuracy")
    assert metrics.per_class_recall(p, y, t_acc)[0] == 0.0  # plain accuracy calls everything safe (90%)
    assert metrics.per_class_recall(p, y, t_bal)[0] == 1.0
    assert metrics.balanced_accuracy(p, y, t_bal) > metrics.balanced_accuracy(p, y, t_acc)


def test_anomaly_probability_crosses_one_half_at_the_threshold():
    e = np.array([0.1, 0.2, 0.3, 0.4])
    p = metrics.anomaly_probability(e, 0.25)
    assert np.all(np.diff(p) < 0) and (p > 0.5).tolist() == [True, True, False, False]
    assert metrics.anomaly_probability([0.25], 0.25)[0] == pytest.approx(0.5)


def test_model_size_counts_parameters_and_bytes_with_buffers():
    """1 MiB of float32 weights plus a 0.25 MiB float32 buffer: 262144 parameters, 1.25 MB; shared modules once."""
    linear, bn = torch.nn.Linear(3, 2), torch.nn.BatchNorm1d(4)
    assert metrics.model_size(linear) == {"params": 8, "mb": round(8 * 4 / 2**20, 3)}
    assert metrics.model_size(linear, bn, linear)["params"] == 16  # the batch norm's running stats are no parameters
    net = torch.nn.Module()
    net.linear = torch.nn.Linear(511, 512)  # 511 * 512 weights + 512 biases = 262144 = 2**18 parameters
    net.register_buffer("table", torch.zeros(2**16))  # a buffer, not a parameter: 2**18 bytes
    assert metrics.model_size(net) == {"params": 2**18, "mb": 1.25}
    assert metrics.model_size(net, net.linear, net) == {"params": 2**18, "mb": 1.25}  # counted once


def test_frames_per_second_is_one_over_the_median_call_not_the_mean(monkeypatch):
    """A scripted clock: calls of 0.1, 0.1 and 1.0 s give 10 frames/s (one slow call does not decide)."""
    durations_s = iter([0.1, 0.1, 1.0])
    now_s = [0.0]

    def perf_counter():
        return now_s[0]

    def call():
        now_s[0] += next(durations_s)

    monkeypatch.setattr(metrics.time, "perf_counter", perf_counter)
    assert metrics.frames_per_second(call, frames=3, warmup=0) == pytest.approx(10.0)
