"""The warning score on scripted timelines: each definition of walkaid/replay/metrics.py, and that
the truth, "always UNSAFE" and "never UNSAFE" score as the definitions promise."""

from __future__ import annotations

import numpy as np
import pytest

from walkaid.config import SENSITIVITY_PRESETS
from walkaid.errors import UserError
from walkaid.horizon import HORIZON_M
from walkaid.replay.metrics import (
    Definitions, blocked_bands, clear_walking, combine, definitions_for, distance_bands, evaluate, find_encounters,
)
from walkaid.runtime.hysteresis import Hysteresis, HysteresisSettings

from .helpers import FPS, scripted_truth, truth_array

N = 240  # 80 s at 3 Hz
HAZARD_A = ("a", 30, 50)  # 1 m at frame 49 (t 16.33 s); within the horizon from frame 39 (3.3 s before)
HAZARD_B = ("b", 120, 140)  # 1 m at frame 139
STANDARD = HysteresisSettings(**SENSITIVITY_PRESETS["standard"])


def score(unsafe: np.ndarray, truth: np.ndarray, p: np.ndarray | None = None) -> dict:
    n = len(truth)
    p = np.where(unsafe, 0.2, 0.9) if p is None else p
    return evaluate(t_s=np.arange(n) / FPS, frame=np.arange(n), p=p, unsafe=unsafe, truth=truth)


def through_hysteresis(p: np.ndarray) -> np.ndarray:
    """The UNSAFE state per tick for probabilities ``p`` at 3 Hz (the standard preset)."""
    h = Hysteresis(STANDARD)
    return np.array([h.update(float(v), i / FPS).value == "UNSAFE" for i, v in enumerate(p)])


@pytest.fixture()
def truth() -> np.ndarray:
    return truth_array(scripted_truth(N, [HAZARD_A, HAZARD_B]))


def test_an_encounter_is_the_1_m_crossing_with_its_blocked_run(truth):
    a, b = find_encounters(truth)
    assert (a.hazard_id, b.hazard_id) == ("a", "b")
    assert a.crossing_t_s == pytest.approx(49 / FPS)
    assert a.blocked_since_t_s == pytest.approx(39 / FPS)  # 1 + 10/3 = 4.33 m <= 4.5 m
    assert not a.sudden and not a.wall


def test_warned_in_time_needs_the_unsafe_state_1_5_s_before_the_line(truth):
    unsafe = np.zeros(N, bool)
    unsafe[44:52] = True  # from 1.67 s before the line: in time
    unsafe[136:142] = True  # from 1.0 s before: too late, though it sounds before the line
    m = score(unsafe, truth)
    assert (m["hazards_scored"], m["hazards_warned"]) == (2, 1)
    assert m["missed"][0]["hazard_id"] == "b"
    assert m["lead_s_median"] == pytest.approx(5 / FPS)


def test_a_warning_that_never_stops_warns_of_everything_and_spends_all_clear_time_unsafe(truth):
    m = score(np.ones(N, bool), truth)
    assert m["warned_fraction"] == 1.0
    assert m["clear_time_unsafe_fraction"] == pytest.approx(1.0)
    assert m["clear_walking_min"] > 0.5


def test_an_alarm_carried_over_from_the_previous_hazard_warns_its_lead_from_when_it_came_into_the_way():
    truth = truth_array(scripted_truth(90, [("a", 10, 30), ("b", 32, 52)]))
    unsafe = np.zeros(90, bool)
    unsafe[20:60] = True  # one span through both hazards
    m = score(unsafe, truth)
    assert m["hazards_warned"] == 2
    b = next(e for e in m["encounters"] if e["hazard_id"] == "b")
    assert b["unsafe_since_t_s"] == pytest.approx(20 / FPS)  # the span began at hazard a ...
    assert b["lead_s"] == pytest.approx(b["crossing_t_s"] - b["blocked_since_t_s"])  # ... but b's lead is its own


def test_a_false_alarm_is_each_stretch_of_clear_walking_spent_unsafe_however_the_alarm_began():
    """Found by a helper: counting onsets only, "always UNSAFE" scored no false alarm, as the truth does."""
    truth = truth_array(scripted_truth(90, [("a", 10, 30), ("b", 32, 52)]))
    clear = clear_walking(truth, np.arange(90) / FPS)
    assert np.flatnonzero(clear[30:]).tolist()[:2] == [6, 7] and clear[58:].all()  # 2 ticks between a and b, then 58 on
    unsafe = np.zeros(90, bool)
    unsafe[20:60] = True  # begun at a, held through the gap, and 2 ticks into the clear walking after b
    assert score(unsafe, truth)["false_alarm_t_s"] == pytest.approx([36 / FPS, 58 / FPS])
    always = score(np.ones(90, bool), truth)
    assert always["false_alarms"] == 3  # one per stretch of clear walking: before a, between, after b
    unsafe[34:] = False  # the alarm for a ends before the way is clear
    unsafe[40:57] = True  # and b's before clear walking begins after it
    assert score(unsafe, truth)["false_alarms"] == 0


def test_a_hazard_that_appears_suddenly_is_listed_not_scored():
    truth = truth_array(scripted_truth(60, [("s", 20, 25)]))  # in the way 1.7 s before the line
    m = score(np.zeros(60, bool), truth)
    assert m["hazards_scored"] == 0
    assert [e["hazard_id"] for e in m["sudden"]] == ["s"]


def test_a_second_hazard_reached_within_one_blocked_run_is_an_encounter_of_its_own():
    """Found by a review: 9002's stairs down, reached 1 m 3.7 s after they came into the way, were dropped without
    a word because a box held the corridor blocked until then (one blocked run held one encounter)."""
    rows = scripted_truth(90, [("box-1", 30, 50)])[:51] + scripted_truth(90, [("stairs-1", 51, 62)], kind="stairs_down")[51:]
    truth = truth_array(rows)
    assert (truth["corridor_distance_m"][39:63] <= HORIZON_M).all()  # one blocked run, from the box to the stairs
    box, stairs = find_encounters(truth)
    assert (box.hazard_id, stairs.hazard_id, stairs.hazard_type) == ("box-1", "stairs-1", "stairs_down")
    assert stairs.crossing_t_s == pytest.approx(61 / FPS) and stairs.blocked_since_t_s == pytest.approx(51 / FPS)
    assert not stairs.sudden  # 3.3 s in the way
    held = np.zeros(90, bool)
    held[40:64] = True  # UNSAFE from the box through the stairs: warned of both
    assert score(held, truth)["hazards_warned"] == 2
    let_go = held.copy()
    let_go[50:58] = False  # all-clear between them: the stairs are missed, and said so
    m = score(let_go, truth)
    assert (m["hazards_scored"], m["hazards_warned"], m["missed"][0]["hazard_id"]) == (2, 1, "stairs-1")
    # standing at the box (its 1 m line crossed twice) or a wall's corner after it still counts once
    again = truth_array(scripted_truth(90, [("box-1", 30, 50)])[:51] + [scripted_truth(90, [("box-1", 30, 50)])[49]] * 3
                        + scripted_truth(90, [("wall-7", 54, 62)], kind="dead_end")[54:])
    assert [e.hazard_id for e in find_encounters(again)] == ["box-1"]


def test_walls_are_scored_apart_from_hazards():
    truth = truth_array(scripted_truth(60, [("wall-3", 10, 30)], kind="dead_end"))
    m = score(np.zeros(60, bool), truth)
    assert (m["hazards_scored"], m["walls_scored"], m["walls_warned"]) == (0, 1, 0)
    assert m["per_type"]["dead_end"]["scored"] == 1


def test_a_false_alarm_is_an_unsafe_onset_during_clear_walking(truth):
    unsafe = np.zeros(N, bool)
    unsafe[80:83] = True  # clear: a false alarm
    unsafe[53:56] = True  # 1 s after hazard a left the corridor: inside the grace, not clear
    m = score(unsafe, truth)
    assert m["false_alarms"] == 1 and m["false_alarm_t_s"] == [pytest.approx(80 / FPS)]
    assert m["false_alarms_per_10min"] == pytest.approx(600.0 / m["clear_walking_s"])


def test_clear_walking_waits_for_the_grace_after_the_corridor_clears(truth):
    t = np.arange(N) / FPS
    clear = clear_walking(truth, t)
    assert not clear[:6].any()  # no history yet
    assert not clear[50] and not clear[50 + 5]  # within 2 s of the hazard
    assert clear[50 + 6]
    # Hazard a is within 5.5 m (horizon + 1 m) from frame 36 on: clear stops then.
    assert clear[35] and not clear[36]


def test_per_frame_balanced_accuracy_leaves_out_the_band_around_the_horizon(truth):
    p = np.where(truth["traversable"] == 1, 0.9, 0.1)
    band = np.abs(truth["corridor_distance_m"] - HORIZON_M) <= 0.25
    wrong_in_band = p.copy()
    wrong_in_band[band] = 1 - wrong_in_band[band]
    for probabilities in (p, wrong_in_band):
        pf = score(np.zeros(N, bool), truth, p=probabilities)["per_frame"]
        assert pf["balanced_accuracy"] == pytest.approx(1.0)
    always_free = score(np.zeros(N, bool), truth, p=np.full(N, 0.9))["per_frame"]
    assert always_free["balanced_accuracy"] == pytest.approx(0.5)


def test_the_truth_scores_perfectly_and_the_trivial_policies_score_as_they_should(truth):
    oracle_p = truth["traversable"].astype(float)
    oracle = score(through_hysteresis(oracle_p), truth, p=oracle_p)
    assert oracle["warned_fraction"] == 1.0 and oracle["false_alarms"] == 0
    assert oracle["clear_time_unsafe_fraction"] == 0.0
    always = score(through_hysteresis(np.zeros(N)), truth, p=np.zeros(N))
    assert always["clear_time_unsafe_fraction"] == pytest.approx(1.0)
    never = score(through_hysteresis(np.ones(N)), truth, p=np.ones(N))
    assert never["hazards_warned"] == 0


@pytest.mark.parametrize("dwell_exit_s", [0.0, 1.0, 1.8, 2.0, 5.0, 10.0])
def test_the_truth_raises_no_false_alarm_whatever_the_exit_dwell(truth, dwell_exit_s):
    """Found by a review: with dwell_exit_s 2.0 (one of tune's settings) the truth's own alarm outlasted the 2 s
    before clear walking began, and the oracle scored 47 false alarms per 10 min (always UNSAFE: 70)."""
    settings = HysteresisSettings(0.45, 0.6, 0.6, dwell_exit_s)
    d = definitions_for(dwell_exit_s, FPS)
    t = np.arange(N) / FPS

    def through(p: np.ndarray) -> dict:
        h = Hysteresis(settings)
        unsafe = np.array([h.update(float(v), i / FPS).value == "UNSAFE" for i, v in enumerate(p)])
        return evaluate(t_s=t, frame=np.arange(N), p=p, unsafe=unsafe, truth=truth, definitions=d)

    oracle = through(truth["traversable"].astype(float))
    assert (oracle["false_alarms"], oracle["clear_time_unsafe_fraction"], oracle["warned_fraction"]) == (0, 0.0, 1.0)
    always = through(np.zeros(N))
    assert always["false_alarms"] >= 1 and always["clear_time_unsafe_fraction"] == 1.0  # there is clear walking to count
    assert d.clear_grace_s == max(Definitions().clear_grace_s, dwell_exit_s + 2 / FPS)


def test_the_references_of_replay_and_tune_use_the_exit_dwell_being_scored(truth):
    from walkaid.config import WalkaidConfig
    from walkaid.replay.recorded import Trace, recorded_parts, reference_rows

    config = WalkaidConfig()
    frames = np.arange(N)
    trace = Trace("scripted", frames, frames / FPS, np.full(N, 0.9), truth, 0.0)
    rows = reference_rows(trace, config, HysteresisSettings(0.45, 0.6, 0.6, 2.0), recorded_parts(config))
    assert rows["oracle"]["false_alarms"] == 0 and rows["always_unsafe"]["false_alarms"] >= 1
    assert rows["oracle"]["definitions"]["clear_grace_s"] == pytest.approx(2.0 + 2 / FPS)


def test_a_missed_hazard_says_whether_the_model_never_saw_it_saw_it_late_or_let_it_go(truth):
    p = np.full(N, 0.9)
    p[46:50] = 0.2  # hazard a: below 0.5 only after its check (frame 44.5, 1.5 s before the line)
    p[131] = 0.2  # hazard b: one low frame before its check, too brief for the 0.6 s dwell
    m = score(through_hysteresis(p), truth, p=p)
    assert m["hazards_warned"] == 0
    assert {e["hazard_id"]: e["missed_because"] for e in m["missed"]} == {"a": "late", "b": "not_held"}
    assert m["missed_because"] == {"unseen": 0, "late": 1, "not_held": 1}
    blind = score(through_hysteresis(np.full(N, 0.9)), truth, p=np.full(N, 0.9))
    assert blind["missed_because"] == {"unseen": 2, "late": 0, "not_held": 0}
    assert combine([m, blind])["missed_because"] == {"unseen": 2, "late": 1, "not_held": 1}
    warned = score(through_hysteresis(truth["traversable"].astype(float)), truth, p=truth["traversable"].astype(float))
    assert warned["missed_because"] == {"unseen": 0, "late": 0, "not_held": 0}
    assert all(e["missed_because"] is None for e in warned["encounters"])


def test_where_it_sees_counts_the_frames_called_blocked_per_distance_band(truth):
    """Each hazard is approached at 1 m/s from 7.3 m to 0.7 m, one frame per 1/3 m (helpers.scripted_truth)."""
    assert distance_bands() == ["0-1 m", "1-2 m", "2-3 m", "3-4 m", "4-4.5 m", "4.5-5.5 m", "over 5.5 m or nothing"]
    assert blocked_bands() == 5
    short = Definitions(horizon_m=3.0)  # a shorter horizon cuts the bands there
    assert distance_bands(short) == ["0-1 m", "1-2 m", "2-3 m", "3-4 m", "over 4 m or nothing"] and blocked_bands(short) == 3
    distance = truth["corridor_distance_m"]
    near_sighted = np.where(distance <= 2.0, 0.2, 0.9)  # sees an obstacle only from 2 m (an edge is in the nearer band)
    rows = {"near-sighted": near_sighted, "oracle": truth["traversable"].astype(float), "always": np.zeros(N), "never": np.ones(N)}
    fractions = {name: [b["called_blocked_fraction"] for b in score(p < 0.5, truth, p=p)["per_distance"].values()]
                 for name, p in rows.items()}
    assert fractions == {"near-sighted": [1, 1, 0, 0, 0, 0, 0], "oracle": [1, 1, 1, 1, 1, 0, 0],
                         "always": [1] * 7, "never": [0] * 7}
    bands = score(near_sighted < 0.5, truth, p=near_sighted)["per_distance"]
    assert [b["frames"] for b in bands.values()] == [4, 6, 6, 6, 2, 6, N - 30]  # 2 hazards; the rest: far or nothing
    both = combine([score(near_sighted < 0.5, truth, p=near_sighted)] * 2)["per_distance"]
    assert [b["frames"] for b in both.values()] == [8, 12, 12, 12, 4, 12, 2 * (N - 30)]
    assert [b["called_blocked_fraction"] for b in both.values()] == fractions["near-sighted"]


def test_the_blocked_frames_per_type_say_how_many_were_called_blocked(truth):
    near_sighted = np.where(truth["corridor_distance_m"] <= 2.0, 0.2, 0.9)
    box = score(near_sighted < 0.5, truth, p=near_sighted)["per_type"]["box"]
    assert (box["frames"], box["frames_called_blocked"]) == (24, 10)  # within the horizon; seen from 2 m
    assert box["frames_called_blocked_fraction"] == pytest.approx(10 / 24)
    assert combine([score(near_sighted < 0.5, truth, p=near_sighted)] * 2)["per_type"]["box"]["frames"] == 48


def test_combine_pools_counts_over_walks(truth):
    unsafe = np.zeros(N, bool)
    unsafe[44:52] = True
    one = score(unsafe, truth)
    both = combine([one, one])
    assert (both["hazards_scored"], both["hazards_warned"]) == (4, 2)
    assert both["clear_walking_s"] == pytest.approx(2 * one["clear_walking_s"])
    assert both["false_alarms_per_10min"] == pytest.approx(one["false_alarms_per_10min"])


def test_combine_pools_walls_and_rates_over_walks_that_differ(truth):
    """Found by an audit: two identical walks could not tell pooled rates from per-walk means, nor warned walls
    from all walls."""
    unsafe = np.zeros(N, bool)
    unsafe[44:52] = True
    one = score(unsafe, truth)  # warns of a, misses b; quiet
    walls = truth_array(scripted_truth(180, [("w1", 30, 50), ("w2", 120, 140)], kind="dead_end"))  # met head-on
    alarm = np.zeros(180, bool)
    alarm[:52] = True  # UNSAFE from the start: a false alarm in clear walking, and w1 warned; w2 missed
    two = score(alarm, walls)
    both = combine([one, two])
    assert (both["walls_scored"], both["walls_warned"]) == (2, 1) and both["hazards_warned"] == 1
    clear_s = one["clear_walking_s"] + two["clear_walking_s"]
    assert one["clear_walking_s"] != two["clear_walking_s"] and two["false_alarms"] >= 1
    pooled = (one["false_alarms"] + two["false_alarms"]) / clear_s * 600
    assert both["false_alarms_per_10min"] == pytest.approx(pooled)
    assert pooled != pytest.approx((one["false_alarms_per_10min"] + two["false_alarms_per_10min"]) / 2)
    unsafe_s = one["clear_time_unsafe_fraction"] * one["clear_walking_s"] + two["clear_time_unsafe_fraction"] * two["clear_walking_s"]
    assert both["clear_time_unsafe_fraction"] == pytest.approx(unsafe_s / clear_s)
    assert both["clear_time_unsafe_fraction"] != pytest.approx(
        (one["clear_time_unsafe_fraction"] + two["clear_time_unsafe_fraction"]) / 2)


def test_truth_without_corridor_distances_is_refused():
    old = truth_array(scripted_truth(30, [("a", 5, 20)]))
    old["corridor_distance_m"] = np.nan
    with pytest.raises(UserError, match="predates the warning horizon"):
        find_encounters(old)


def test_a_shorter_horizon_shortens_the_blocked_run(truth):
    (a, _), (a2, _) = find_encounters(truth), find_encounters(truth, Definitions(horizon_m=3.0, min_approach_s=1.0))
    assert a2.blocked_since_t_s > a.blocked_since_t_s
