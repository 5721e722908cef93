"""The automatic positive rule (2.4 s at >= 0.3 m/s → the middle frame) and `walkaid annotate`."""

from __future__ import annotations

import numpy as np
import pytest

from walkaid.data.annotate import annotate_walk, auto_positive, certifies_horizon, speed_rule
from walkaid.data.walk import LabelRow, open_walk
from walkaid.data.walk_writer import write_labels

from .helpers import write_walk


def _rule(speeds, hz=5.0, **kw):
    t = np.arange(len(speeds)) / hz
    return auto_positive(t, np.asarray(speeds, float), **kw)


def test_exactly_window_marks_only_the_middle():
    # 5 Hz: moving at samples 2..14 = t 0.4..2.8 s, exactly 2.4 s; stopped around it.
    speeds = [0.0] * 2 + [1.0] * 13 + [0.0] * 5
    positive = _rule(speeds)
    assert np.flatnonzero(positive).tolist() == [8]  # t = 1.6 s, the middle of 0.4..2.8


def test_just_short_of_window_gives_nothing():
    speeds = [0.0] * 2 + [1.0] * 12 + [0.0] * 5  # 2.2 s of motion
    assert not _rule(speeds).any()


def test_long_walk_positives_are_the_interior_and_ends_excluded():
    speeds = [1.0] * 30  # 5 Hz, 0 .. 5.8 s
    positive = _rule(speeds)
    t = np.arange(30) / 5.0
    expected = (t >= 1.2 - 1e-9) & (t <= t[-1] - 1.2 + 1e-9)
    assert positive.tolist() == expected.tolist()
    assert not positive[:6].any() and not positive[-6:].any()


def test_dip_below_min_speed_breaks_the_interval():
    speeds = [1.0] * 40
    speeds[20] = 0.29  # one slow sample at t = 4.0 s
    positive = _rule(speeds)
    t = np.arange(40) / 5.0
    near_dip = np.abs(t - 4.0) <= 1.2 + 1e-9
    assert not positive[near_dip].any()
    assert positive[(~near_dip) & (t >= 1.2) & (t <= t[-1] - 1.2)].all()
    # Exactly at the threshold counts as moving.
    speeds[20] = 0.3
    assert _rule(speeds)[20]


def test_stops_and_parameters():
    speeds = [1.0] * 15 + [0.0] * 10 + [1.0] * 15  # two 2.8 s bursts split by a stop
    positive = _rule(speeds)
    assert positive[7] and positive[32] and not positive[15:25].any()
    assert not _rule(speeds, min_speed_mps=1.5).any()
    assert _rule(speeds, window_s=1.0).sum() > positive.sum()


def test_telemetry_dropout_is_not_continuous():
    t = np.concatenate([np.arange(0, 3, 0.2), np.arange(5, 8, 0.2)])  # 2 s with no samples
    positive = auto_positive(t, np.ones_like(t))  # max gap defaults to 1.5 x 0.2 s
    reaches_into_gap = (t + 1.2 > 2.8 + 0.3 + 1e-9) & (t - 1.2 < 5.0 - 0.3 - 1e-9)
    interior = (t >= 1.2 - 1e-9) & (t <= t[-1] - 1.2 + 1e-9)
    assert reaches_into_gap.sum() >= 10 and not positive[reaches_into_gap].any()
    assert positive[interior & ~reaches_into_gap].all()
    assert auto_positive(t, np.ones_like(t), max_gap_s=3.0)[interior].all()


def test_annotate_walk_keeps_hand_labels(tmp_path):
    speeds = [1.0] * 12 + [0.0] * 4  # 3 Hz: moving 0..3.67 s; frames 4..8 (t 1.33..2.67) positive
    walk_dir = write_walk(tmp_path / "w", speeds)
    write_labels(walk_dir, [LabelRow(5, 5 / 3, 0, "hand"), LabelRow(14, 14 / 3, 0, "hand"), LabelRow(0, 0.0, 1, "auto")])
    report = annotate_walk(walk_dir, horizon_m=None)  # the paper's rule alone
    labels = open_walk(walk_dir).labels
    by_frame = {int(r["frame"]): (int(r["label"]), str(r["source"])) for r in labels}
    expected_auto = np.flatnonzero(auto_positive(np.arange(16) / 3.0, np.array(speeds)))
    assert expected_auto.tolist() == [4, 5, 6, 7, 8]
    assert by_frame == {4: (1, "auto"), 5: (0, "hand"), 6: (1, "auto"), 7: (1, "auto"), 8: (1, "auto"), 14: (0, "hand")}
    assert (report.positive, report.hand, report.unlabelled) == (4, 2, 10)
    # Idempotent: running again changes nothing.
    annotate_walk(walk_dir, horizon_m=None)
    again = {int(r["frame"]): (int(r["label"]), str(r["source"])) for r in open_walk(walk_dir).labels}
    assert again == by_frame


def test_rule_rejects_bad_input():
    with pytest.raises(ValueError):
        auto_positive(np.array([0.0, 0.0]), np.array([1.0, 1.0]))


def test_positives_must_certify_the_horizon_straight_ahead():
    t = np.arange(30) / 3.0
    speed = np.where(t < 6.0, 1.0, 0.0)  # 1 m/s straight for 6 s, then a stop
    straight = certifies_horizon(t, speed, np.zeros_like(t), horizon_m=2.0)
    # Frame i needs 2 m (6 intervals of 1/3 s) of walking after it; the last moving sample is frame 17.
    assert np.flatnonzero(straight).tolist() == list(range(0, 13))
    turning = certifies_horizon(t, speed, np.full_like(t, 0.6), horizon_m=2.0)  # about 34 degrees a second
    assert not turning.any()
    assert not certifies_horizon(t, np.full_like(t, np.nan), np.zeros_like(t), horizon_m=2.0).any()


def test_the_speed_rule_with_the_horizon_is_the_paper_rule_and_the_certificate(tmp_path):
    speeds = [1.0] * 20 + [0.0] * 6
    walk = open_walk(write_walk(tmp_path / "w", speeds))
    paper = speed_rule(walk.telemetry, horizon_m=None)
    both = speed_rule(walk.telemetry, horizon_m=3.0)
    assert both.sum() < paper.sum() and not (both & ~paper).any()
    assert annotate_walk(walk.path, horizon_m=3.0).positive == int(both.sum())
