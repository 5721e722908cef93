"""A caregiver's hazards.csv: read strictly, and scored as the simulator's truth would be."""

import numpy as np
import pytest

from walkaid.data.hazard_spans import HazardSpan, read_hazard_spans, spans_truth
from walkaid.data.walk import TRUTH_DTYPE
from walkaid.errors import UserError
from walkaid.horizon import CRITICAL_M, HORIZON_M
from walkaid.replay.metrics import clear_walking, find_encounters


def write(tmp_path, text):
    path = tmp_path / "hazards.csv"
    path.write_text(text)
    return path


def test_reads_spans_with_comments_and_calls_walls_dead_ends(tmp_path):
    path = write(tmp_path, "# the guided walk of 3 May\nstart_s,end_s,what\n12.5,16,box\n\n40,44.5,wall\n")
    spans = read_hazard_spans(path)
    assert spans == [HazardSpan(12.5, 16.0, "box"), HazardSpan(40.0, 44.5, "wall")]
    assert [s.hazard_type for s in spans] == ["box", "dead_end"]


@pytest.mark.parametrize("body, message", [
    ("start,end,what\n1,2,box\n", "first line must be the header"),
    ("start_s,end_s,what\n1,two,box\n", ":2: start_s and end_s must be numbers"),
    ("start_s,end_s,what\n3,2,box\n", ":2: a span needs 0 <= start_s < end_s"),
    ("start_s,end_s,what\n1,5,box\n4,8,door\n", ":3: starts at 4 s, before the previous span ends at 5 s"),
    ("start_s,end_s,what\n1,5,\n", ":2: what must be a word"),
    ("start_s;end_s;what\n1;5;box\n", ":1: the first line must be the header start_s,end_s,what (lower case, commas), "
                                         "got 'start_s;end_s;what'"),  # a spreadsheet of a comma-decimal locale
    ("\n\n", ": empty; the first line must be the header"),
    ("start_s,end_s,what\n1,5\n", ":2: 2 values"),
    ("start_s,end_s,what\n12,5,16.0,bin\n", ":2: 4 values; a span is start_s,end_s,what (a decimal comma? seconds take "
                                            "a point: 12.5)"),  # found by a walk-through
    ("start_s,end_s,what\n100,105,box\n", ":2: starts at 100 s, after the walk's end at 60 s"),
    # a span running past the walk would have no 1 m crossing: the hazard would vanish from the score
    ("start_s,end_s,what\n1,300,box\n", ":2: ends at 300 s, after the walk's end at 60 s"),
    ("start_s,end_s,what\n1_0,3_0,box\n", ":2: start_s and end_s must be numbers"),  # float() would read 10, 30
    ('start_s,end_s,what\n1,3,"box\n', ":2: a quote is not closed"),
    ("start_s,end_s,what\nnan,5,box\n", ":2: start_s and end_s must be numbers"),
    ("start_s,end_s,what\n-1,5,box\n", ":2: start_s and end_s must be numbers of seconds (like 12.5) from the walk's "
                                         "start, 0 or more, got '-1', '5'"),  # found by a caregiver: the bound was not said
])
def test_refuses_a_bad_file_in_one_line_naming_file_and_line(tmp_path, body, message):
    with pytest.raises(UserError) as err:
        read_hazard_spans(write(tmp_path, body), walk_end_s=60.0)
    assert message in str(err.value) and str(tmp_path / "hazards.csv") in str(err.value)
    assert "\n" not in str(err.value)


def test_a_file_that_is_not_utf8_text_is_named_so_in_one_line(tmp_path):
    """Found by a walk-through: a spreadsheet's CSV in a legacy code page showed Python's codec error."""
    path = tmp_path / "hazards.csv"
    path.write_bytes("start_s,end_s,what\n1,5,Stra\u00dfenschild\n".encode("cp1252"))
    with pytest.raises(UserError, match=r"hazards.csv: not UTF-8 text; save the hazard spans as CSV UTF-8 "
                                        r"\(start_s,end_s,what\)$"):
        read_hazard_spans(path)


def test_a_span_may_end_within_half_a_second_of_the_walks_end(tmp_path):
    assert read_hazard_spans(write(tmp_path, "start_s,end_s,what\n50,60.5,box\n"), walk_end_s=60.0)[0].end_s == 60.5


def test_a_spreadsheets_byte_order_mark_is_read_as_the_header(tmp_path):
    path = tmp_path / "hazards.csv"
    path.write_bytes("start_s,end_s,what\r\n1,5,box\r\n".encode("utf-8-sig"))  # Excel's "CSV UTF-8"
    assert read_hazard_spans(path) == [HazardSpan(1.0, 5.0, "box")]


def test_spans_become_encounters_at_their_end_and_clear_walking_elsewhere():
    t_s = np.arange(0, 60, 1 / 3)
    spans = [HazardSpan(10.0, 15.0, "box"), HazardSpan(30.0, 31.0, "person"), HazardSpan(45.0, 50.0, "wall")]
    truth = spans_truth(spans, np.arange(len(t_s)), t_s, TRUTH_DTYPE)
    encounters = find_encounters(truth)
    assert [e.hazard_type for e in encounters] == ["box", "person", "dead_end"]
    assert [e.hazard_id for e in encounters] == ["box-1", "person-2", "wall-3"]  # the caregiver's words, not span-N
    assert [e.wall for e in encounters] == [False, False, True]
    assert np.allclose([e.crossing_t_s for e in encounters], [15.0, 31.0, 50.0], atol=1e-6)
    assert [e.sudden for e in encounters] == [False, True, False]  # 1 s of warning is too short for anyone
    d = truth["corridor_distance_m"]
    assert np.isclose(d[np.argmin(np.abs(t_s - 10.0))], HORIZON_M) and np.isclose(d[np.argmin(np.abs(t_s - 15.0))], CRITICAL_M)
    assert np.all(truth["traversable"][(t_s > 10.01) & (t_s < 15)] == 0)
    clear = clear_walking(truth, t_s)
    assert clear[(t_s > 20) & (t_s < 29)].all() and not clear[(t_s > 10) & (t_s < 17)].any()


def test_the_obstacle_is_there_just_before_a_span_and_just_after_it_as_in_a_simulated_walk():
    """Found by a helper: an early warning counted as a false alarm, and standing at the obstacle as clear walking."""
    from walkaid.data.hazard_spans import AT_HAZARD_S
    from walkaid.horizon import CLEAR_MARGIN_M

    t_s = np.arange(0, 40, 1 / 3)
    truth = spans_truth([HazardSpan(10.0, 15.0, "box")], np.arange(len(t_s)), t_s, TRUTH_DTYPE)
    d, free = truth["corridor_distance_m"], truth["traversable"] == 1
    lead_s = CLEAR_MARGIN_M / ((HORIZON_M - CRITICAL_M) / 5.0)  # the approach's own pace, back to the margin
    before = (t_s >= 10.0 - lead_s + 1e-6) & (t_s < 10.0 - 1e-6)
    assert before.sum() >= 3 and np.all((d[before] > HORIZON_M) & (d[before] <= HORIZON_M + CLEAR_MARGIN_M)) and free[before].all()
    assert np.isnan(d[t_s < 10.0 - lead_s - 1e-6]).all()
    at = (t_s > 15.0) & (t_s <= 15.0 + AT_HAZARD_S + 1e-6)
    assert np.all(d[at] < CRITICAL_M) and not free[at].any()  # blocked while the wearer is at it
    assert np.isnan(d[t_s > 15.0 + AT_HAZARD_S + 1e-6]).all()
    clear = clear_walking(truth, t_s)
    assert not clear[before].any() and not clear[(t_s > 15) & (t_s < 15 + AT_HAZARD_S + 2.0)].any()
    assert clear[t_s > 15 + AT_HAZARD_S + 2.0 + 1e-6].all()  # then the 2 s grace, as after a simulated hazard


def test_a_recorded_walk_without_truth_reads_the_caregivers_spans(tmp_path):
    from walkaid.data.walk import CameraModel, WalkMeta, open_walk
    from walkaid.data.walk_writer import WalkWriter

    meta = WalkMeta(fps=3.0, width_px=16, height_px=16, camera=CameraModel(), source="camera", building="home")
    with WalkWriter(tmp_path / "walk", meta, video="png") as writer:
        for i in range(30):
            writer.add(np.zeros((16, 16, 3), np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    assert open_walk(tmp_path / "walk").truth is None
    (tmp_path / "walk" / "hazards.csv").write_text("start_s,end_s,what\n2,6,door\n")
    walk = open_walk(tmp_path / "walk")
    assert walk.truth_source == "caregiver" and len(walk.truth) == 30
    assert set(walk.truth["hazard_type"]) == {"", "door"}
    (tmp_path / "walk" / "hazards.csv").write_text("start_s,end_s,what\n20,26,door\n")
    with pytest.raises(UserError, match="after the walk's end"):
        open_walk(tmp_path / "walk")


def test_a_simulated_walk_keeps_its_truth_and_says_hazards_csv_is_ignored(tmp_path, caplog):
    from walkaid.data.walk import CameraModel, TruthRow, WalkMeta, open_walk
    from walkaid.data.walk_writer import WalkWriter

    meta = WalkMeta(fps=3.0, width_px=16, height_px=16, camera=CameraModel(), source="simulator", building="b")
    with WalkWriter(tmp_path / "walk", meta, video="png") as writer:
        for i in range(30):
            writer.add(np.zeros((16, 16, 3), np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0, truth=TruthRow(traversable=True))
    (tmp_path / "walk" / "hazards.csv").write_text("start_s,end_s,what\n2,6,door\n")
    with caplog.at_level("WARNING"):
        walk = open_walk(tmp_path / "walk")
    assert walk.truth_source == "simulator" and set(walk.truth["hazard_type"]) == {""}
    assert "hazards.csv: ignored, the walk has the simulator's truth.csv" in caplog.text


def test_each_span_is_scored_even_when_the_next_one_follows_closely_or_is_long():
    """Found by a helper: the next span's approach overwrote the previous one's 1 m line, so it vanished from the score."""
    t_s = np.arange(0, 130, 1 / 3)
    for spans in ([HazardSpan(10.0, 14.0, "bin"), HazardSpan(14.7, 18.0, "box")],  # the next thing right behind it
                  [HazardSpan(93.0, 96.0, "glass door"), HazardSpan(100.0, 117.0, "wall")]):  # a slow approach reaching back
        encounters = find_encounters(spans_truth(spans, np.arange(len(t_s)), t_s, TRUTH_DTYPE))
        assert [e.hazard_type for e in encounters] == [s.hazard_type for s in spans]
        assert np.allclose([e.crossing_t_s for e in encounters], [s.end_s for s in spans], atol=1e-6)
        assert not any(e.sudden for e in encounters)
    t_s[42] = 14.0 - 1e-11  # a frame a hair before the end is not yet at the 1 m line (found by a reviewer)
    spans = [HazardSpan(10.0, 14.0, "bin"), HazardSpan(14.6, 18.0, "box")]
    assert len(find_encounters(spans_truth(spans, np.arange(len(t_s)), t_s, TRUTH_DTYPE))) == 2


def test_spans_too_close_to_score_apart_are_refused_naming_the_line(tmp_path):
    t_s = np.arange(0, 60, 1 / 3)
    spans = read_hazard_spans(write(tmp_path, "start_s,end_s,what\n10,14,bin\n14.2,18,box\n"))
    with pytest.raises(UserError, match=r"hazards.csv:3: starts at 14.2 s, too soon after the span that ends at 14 s.*"
                                        r"\(start it at 14.34 s or later\)"):
        spans_truth(spans, np.arange(len(t_s)), t_s, TRUTH_DTYPE, source=tmp_path / "hazards.csv")
    spans[1] = HazardSpan(14.34, 18.0, "box")
    assert len(find_encounters(spans_truth(spans, np.arange(len(t_s)), t_s, TRUTH_DTYPE))) == 2
    uneven = np.concatenate([np.arange(0, 14.01, 1 / 3), np.arange(15, 60, 1 / 3)])  # a second without frames
    with pytest.raises(UserError, match=r"\(start it at 15.01 s or later\)"):  # the rule is the rows', not a typical gap's
        spans_truth([HazardSpan(10.0, 14.0, "bin"), HazardSpan(15.0, 19.0, "box")], np.arange(len(uneven)), uneven, TRUTH_DTYPE)


def test_a_span_ending_after_the_last_frame_is_scored_at_the_last_frame_and_starts_at_its_start():
    """Found by a helper: end_s up to half a second past the last frame was accepted, then never scored; then
    (found by a reviewer) its line was shifted, blocking a row before its start and joining it to the span before."""
    t_s = np.arange(0, 120, 1 / 3)  # the last frame at 119.67 s
    encounters = find_encounters(spans_truth([HazardSpan(110.0, 120.1, "wall")], np.arange(len(t_s)), t_s, TRUTH_DTYPE))
    assert len(encounters) == 1 and np.isclose(encounters[0].crossing_t_s, t_s[-1])
    truth = spans_truth([HazardSpan(117.1, 119.8, "box")], np.arange(len(t_s)), t_s, TRUTH_DTYPE)
    assert truth["traversable"][t_s < 117.1].all()
    assert find_encounters(truth)[0].sudden  # its first frame, 117.33 s, is under 2.5 s before its end
    spans = [HazardSpan(100.0, 108.9, "bin"), HazardSpan(110.1, 120.1, "wall")]
    assert [e.hazard_type for e in find_encounters(spans_truth(spans, np.arange(len(t_s)), t_s, TRUTH_DTYPE))] == ["bin", "dead_end"]


def test_a_span_whose_end_falls_in_a_gap_of_the_recording_is_still_scored():
    """Found by a reviewer: with no frame within a second after end_s, the span had no row at 1 m and vanished."""
    t_s = np.concatenate([np.arange(0, 13.9, 1 / 3), np.arange(15.2, 60, 1 / 3)])
    truth = spans_truth([HazardSpan(10.0, 14.0, "box"), HazardSpan(40.0, 44.0, "bin")], np.arange(len(t_s)), t_s, TRUTH_DTYPE)
    encounters = find_encounters(truth)
    assert [e.hazard_type for e in encounters] == ["box", "bin"] and np.allclose([e.crossing_t_s for e in encounters], [14.0, 44.0], atol=0.05)


def test_a_span_that_holds_no_frame_is_refused_naming_the_nearest_frames():
    """Found by a caregiver's walk-through: minutes typed as decimals (0.41-0.45 for 0:41-0:45) were scored as a
    span at the next frame, 0.7-0.7 s in the report, a time the file never said."""
    t_s = np.arange(0, 60, 1 / 3)
    with pytest.raises(UserError, match=r"hazards.csv:2: 0.41-0.45 s holds no frame of the walk \(the nearest at 0.33 s "
                                        r"and 0.67 s\).*minutes typed as seconds"):
        spans_truth([HazardSpan(0.41, 0.45, "bag", 2)], np.arange(len(t_s)), t_s, TRUTH_DTYPE)
    gap = np.concatenate([np.arange(0, 13.9, 1 / 3), np.arange(15.2, 60, 1 / 3)])  # a second without frames: a span there
    assert len(spans_truth([HazardSpan(14.0, 15.1, "box", 2)], np.arange(len(gap)), gap, TRUTH_DTYPE)) == len(gap)


def test_what_may_be_a_word_of_any_language(tmp_path):
    """Found by a caregiver's walk-through: 'Mülltonne' was refused as not 'a word of letters'."""
    spans = read_hazard_spans(write(tmp_path, "start_s,end_s,what\n1,5,Mülltonne\n8,12,poubelle à roulettes\n"))
    assert [s.what for s in spans] == ["Mülltonne", "poubelle à roulettes"]
