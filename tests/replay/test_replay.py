"""Replay of a small simulated walk through the live loop, with the exporter's untrained model."""

from __future__ import annotations

import csv
import json
import re
import wave

import cv2
import numpy as np
import pytest

from walkaid.config import WalkaidConfig
from walkaid.replay.replay import TIMELINE_COLUMNS, run_replay


@pytest.fixture(scope="module")
def replayed(sim_walk, tiny_model, tmp_path_factory):
    """Two replays of the same walk with the same config and model."""
    outs = [tmp_path_factory.mktemp("replay") / f"run{i}" for i in (1, 2)]
    summaries = [run_replay(sim_walk, out, WalkaidConfig(), model_path=str(tiny_model), progress=False) for out in outs]
    return outs, summaries


def test_a_replays_event_log_is_whole_whatever_the_live_logs_size_limit(tiny_model, tmp_path):
    """Found by an interruption audit: logging.max_bytes rotated replay's own events.jsonl, and with no backups
    deleted its start and every tick before the last 34, without a word."""
    from walkaid.data.sim.simulate import SimSettings, simulate_walk

    walk = simulate_walk(tmp_path / "walk", seed=2, settings=SimSettings(seconds=20.0, size_px=48, video="png"))
    config = WalkaidConfig.model_validate({"logging": {"max_bytes": 10_000}})  # the smallest allowed
    summary = run_replay(walk, tmp_path / "out", config, model_path=str(tiny_model), video=False, report=False,
                         progress=False)
    log = tmp_path / "out" / "events.jsonl"
    events = [json.loads(line) for line in log.read_text().splitlines()]
    assert log.stat().st_size > 10_000 and events[0]["event"] == "start" and events[-1]["event"] == "stop"
    assert len(events) == summary["ticks"] + 2 and sorted(p.name for p in log.parent.glob("events*")) == ["events.jsonl"]


def test_every_output_exists_and_parses(replayed, sim_walk):
    (out, _), (summary, _) = replayed
    with open(out / "timeline.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == TIMELINE_COLUMNS
    assert len(rows) == summary["ticks"] >= 17  # 6 s at 3 Hz
    assert all(0.0 <= float(r["p"]) <= 1.0 for r in rows)
    assert {r["truth"] for r in rows} <= {"0", "1"}  # the simulator's truth on every tick
    assert rows[0]["sound"] == "ready"

    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert events[0]["event"] == "start" and events[-1]["event"] == "stop"
    ticks = events[1:-1]
    assert len(ticks) == len(rows)
    assert [e["frame"] for e in ticks] == [int(r["frame"]) for r in rows]
    assert not any("timings_ms" in e or "wall_time" in e for e in ticks)

    with wave.open(str(out / "audio.wav")) as w:  # time-aligned: as long as the replayed walk
        seconds = w.getnframes() / w.getframerate()
        assert w.getnchannels() == 2
    assert seconds == pytest.approx(summary["ticks"] / 3.0, abs=0.5)

    video = cv2.VideoCapture(str(out / "annotated.mp4"))
    assert video.isOpened() and int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == summary["ticks"]
    ok, frame = video.read()
    video.release()
    assert ok and frame.shape[1] > frame.shape[0]  # input and I' side by side

    html = (out / "report.html").read_text()
    assert "timeline.png" in html and (out / "timeline.png").read_bytes()[:4] == b"\x89PNG"
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["partial"] is False and on_disk["kind"] == "walk"
    assert on_disk["metrics"]["per_frame"]["frames"] == len(rows)
    assert on_disk["speed"]["x_realtime"] > 0
    assert set(on_disk["outputs"]) >= {"timeline.csv", "events.jsonl", "audio.wav", "annotated.mp4", "report.html",
                                       "timeline.png", "summary.json"}


def test_two_replays_are_byte_identical(replayed):
    (a, b), _ = replayed
    for name in ("timeline.csv", "events.jsonl", "audio.wav"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_replay_uses_walk_time(replayed, sim_walk):
    from walkaid.data.walk import open_walk

    (out, _), _ = replayed
    with open(out / "timeline.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    walk_t = open_walk(sim_walk).telemetry["t_s"]
    for r in rows:  # each tick at k / 3 Hz decides on the frame captured then
        assert float(walk_t[int(r["frame"])]) == pytest.approx(float(r["t_s"]), abs=1e-3)


def test_a_non_empty_out_is_refused_without_force(replayed, sim_walk, tiny_model, capsys):
    from walkaid.cli import main

    (out, _), _ = replayed
    before = (out / "timeline.csv").read_bytes()
    assert main(["replay", str(sim_walk), "--model", str(tiny_model), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "timeline.csv").read_bytes() == before


def test_force_replaces_the_earlier_replay(replayed, sim_walk, tiny_model, tmp_path):
    import shutil

    (out, _), _ = replayed
    again = tmp_path / "again"
    shutil.copytree(out, again)
    (again / "mynotes.txt").write_text("mine")
    summary = run_replay(sim_walk, again, WalkaidConfig(), model_path=str(tiny_model), progress=False, force=True)
    for name in ("timeline.csv", "events.jsonl"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name
    # kept, and not listed as the replay's (found by a tester)
    assert (again / "mynotes.txt").read_text() == "mine" and "mynotes.txt" not in summary["outputs"]


def test_realtime_paces_like_live(tmp_path, tiny_model, monkeypatch):
    """--realtime runs on the system clock, and the loop sleeps until each tick is due: 1 / inference_hz apart."""
    from walkaid.runtime.clock import SystemClock

    from .helpers import scripted_truth, write_scripted_walk

    due_s, sleep_until = [], SystemClock.sleep_until

    def recording_sleep_until(clock, deadline_s, interrupt=None):
        due_s.append(deadline_s)
        return sleep_until(clock, deadline_s, interrupt)

    monkeypatch.setattr(SystemClock, "sleep_until", recording_sleep_until)
    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(6, []))  # 2 s at 3 fps
    summary = run_replay(walk, tmp_path / "out", WalkaidConfig(), model_path=str(tiny_model), progress=False,
                         video=False, realtime=True)
    # As live, a slow first inference (warm-up on a loaded machine) may skip a tick; never more.
    assert summary["ticks"] in (5, 6)
    assert summary["frames_replayed"] == summary["ticks"]
    assert summary["speed"]["realtime"] is True
    html = (tmp_path / "out" / "report.html").read_text()
    assert "href='audio.wav'" in html and "annotated.mp4" not in html  # no link to a video not written
    periods = (np.array(due_s) - due_s[0]) * 3.0  # in ticks of the 3 Hz loop
    assert len(due_s) >= summary["ticks"] and np.allclose(periods, np.round(periods)) and np.all(np.diff(periods) > 0)
    # Found by a tester: the event log's times were the machine's monotonic clock, not walk time as audio.wav's are
    events = [json.loads(line) for line in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    ticks = [e["t_s"] for e in events if "tick" in e]
    assert 0.0 <= events[0]["t_s"] < 0.5 and 0.0 <= ticks[0] < 0.5 and ticks[-1] < 2.5


def test_the_report_says_why_a_hazard_was_missed():
    """As the console does: '(p never below 0.5)' beside the missed hazard, not just that it was missed."""
    from walkaid.replay.report import _thumbnail_requests

    metrics = {"definitions": {"lead_s": 1.5, "critical_m": 1.0},
               "encounters": [{"crossing_t_s": 5.0, "hazard_type": "box", "hazard_id": "box-1", "missed_because": "unseen",
                               "wall": False, "warned": False}]}
    events = _thumbnail_requests({"t_s": np.arange(0, 10, 1 / 3)}, metrics)
    assert events[0]["text"] == "box box-1: not warned 1.5 s before the walker was within 1 m of it (p never below 0.5)"


def test_a_missed_wall_gets_its_frames_and_its_console_line_like_a_missed_hazard():
    """Found by a tester: the report promised frames around each missed hazard, but a missed wall had none."""
    from walkaid.replay.report import _thumbnail_requests, console_summary

    wall = {"crossing_t_s": 7.0, "hazard_type": "dead_end", "hazard_id": "wall-97", "missed_because": "late",
            "wall": True, "warned": False, "lead_s": None}
    box = {**wall, "crossing_t_s": 3.0, "hazard_type": "box", "hazard_id": "box-1", "wall": False, "warned": True, "lead_s": 2.0}
    metrics = {"definitions": {"lead_s": 1.5, "critical_m": 1.0}, "encounters": [box, wall], "missed": [],
               "hazards_scored": 1, "hazards_warned": 1, "walls_scored": 1, "walls_warned": 0, "false_alarms": 0,
               "clear_walking_min": 1.0, "false_alarms_per_10min": 0.0, "clear_time_unsafe_fraction": 0.0}
    events = _thumbnail_requests({"t_s": np.arange(0, 10, 1 / 3)}, metrics)
    assert [e["kind"] for e in events] == ["missed"] and events[0]["text"].startswith("dead_end wall-97: not warned")
    printed = console_summary({"ticks": 30, "inference_hz": 3.0, "input": "w", "metrics": metrics}, "out")
    assert "walls met head-on, warned in time: 0 of 1\n  missed dead_end wall-97 at 7.0 s (p fell too late)" in printed


def test_the_report_shows_the_faults_the_wearer_heard(tmp_path, tiny_model):
    """Found by a tester: two fault sounds in audio.wav, but the timeline and the report showed no fault."""
    from walkaid.data.walk import CameraModel, TruthRow, WalkMeta
    from walkaid.data.walk_writer import WalkWriter

    from .helpers import in_circle

    rng = np.random.default_rng(0)
    meta = WalkMeta(fps=3.0, width_px=32, height_px=32, camera=CameraModel(), source="test", building="t")
    stuck = in_circle(rng.integers(0, 255, (32, 32, 3), dtype=np.uint8))
    with WalkWriter(tmp_path / "walk", meta, video="png") as writer:
        for i in range(45):  # frames 9-24 bit-identical: a frozen camera from 3 s for 5 s
            image = stuck if 9 <= i <= 24 else in_circle(rng.integers(0, 255, (32, 32, 3), dtype=np.uint8))
            writer.add(image, t_s=i / 3.0, speed_mps=1.0, yaw_rate_rps=0.0, truth=TruthRow(traversable=True))
    summary = run_replay(tmp_path / "walk", tmp_path / "out", WalkaidConfig(), model_path=str(tiny_model),
                         progress=False, video=False)
    assert summary["sounds"].get("fault", 0) >= 1
    html = (tmp_path / "out" / "report.html").read_text()
    assert "<h2>Faults (the wearer heard the fault sound" in html and "camera lost: frozen: identical frames" in html


def test_a_walk_without_truth_is_said_to_be_unscored(tmp_path, tiny_model):
    """Found by a walk-through: a simulated walk whose truth.csv was gone replayed with no word of a score."""
    from walkaid.replay.report import console_summary

    from .helpers import scripted_truth, write_scripted_walk

    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(30, [("a", 10, 20)]))
    (walk / "truth.csv").unlink()
    summary = run_replay(walk, tmp_path / "out", WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False)
    assert summary["metrics"] is None
    assert "warnings not scored: the walk has no truth.csv or hazards.csv" in console_summary(summary, tmp_path / "out")
    assert "warnings not scored: a video carries no truth" in console_summary({**summary, "kind": "video"}, tmp_path)
    assert "warnings not scored: an image folder carries" in console_summary({**summary, "kind": "images"}, tmp_path)


def test_the_replay_shows_the_ceiling_and_both_floors_beside_the_model(tmp_path, tiny_model):
    """Found by a helper: the replay and the demo printed the model's figures alone."""
    from walkaid.replay.report import console_summary

    from .helpers import scripted_truth, write_scripted_walk

    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(90, [("a", 30, 50)]))
    summary = run_replay(walk, tmp_path / "out", WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False)
    r = summary["references"]
    assert r["oracle"]["hazards_warned"] == r["oracle"]["hazards_scored"] == 1 and r["oracle"]["false_alarms"] == 0
    assert r["always_unsafe"]["hazards_warned"] == 1 and r["always_unsafe"]["clear_time_unsafe_fraction"] == 1.0
    assert r["always_unsafe"]["false_alarms"] >= 1  # it alarms through clear walking: not "no false alarm"
    assert r["never_unsafe"]["hazards_warned"] == 0 and r["never_unsafe"]["per_frame"]["balanced_accuracy"] == 0.5
    # every figure of the model's that summary.json breaks down has the references' beside it (floors audit)
    m = summary["metrics"]
    assert set(r["oracle"]["per_type"]) == set(m["per_type"]) and set(r["oracle"]["per_distance"]) == set(m["per_distance"])
    assert r["never_unsafe"]["missed_because"]["unseen"] == 1 and r["never_unsafe"]["lead_s_min"] is None
    assert r["always_unsafe"]["lead_s_min"] >= r["oracle"]["lead_s_min"] > 0
    seen = [band for band, c in r["always_unsafe"]["per_distance"].items() if c["frames"]]
    assert seen and all(r["always_unsafe"]["per_distance"][b]["called_blocked_fraction"] == 1.0 for b in seen)
    printed = console_summary(summary, tmp_path / "out")
    assert "oracle (truth as p): 1 of 1 warned" in printed and "never UNSAFE (p = 1): 0 of 1 warned" in printed
    html = (tmp_path / "out" / "report.html").read_text()
    assert all(name in html for name in ("this model", "oracle (truth as p)", "always UNSAFE (p = 0)", "never UNSAFE (p = 1)"))
    # a share, as the console writes it (found by a caregiver: 0.163 in the report, 16% in the console)
    assert re.search(r"<th>clear walking spent UNSAFE</th><td>\d+%</td>(<td>\d+%</td>){3}</tr>", html)


def test_replay_says_where_it_writes_what_the_config_would_have_run_write(tmp_path, tiny_model, caplog):
    """Found by a tester: the config's audio.recording_path and logging.event_log stayed empty without a word."""
    import logging

    from walkaid.config import parse_config

    from .helpers import scripted_truth, write_scripted_walk

    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(6, []))
    config = parse_config(f"audio:\n  backend: recording\n  recording_path: {tmp_path / 'r.wav'}\n"
                          f"logging:\n  event_log: {tmp_path / 'e.jsonl'}\n")
    with caplog.at_level(logging.INFO, logger="walkaid.replay.replay"):
        run_replay(walk, tmp_path / "out", config, model_path=str(tiny_model), progress=False, video=False)
    said = caplog.text
    assert f"audio.recording_path {tmp_path / 'r.wav'} is for `walkaid run`: replay writes" in said
    assert f"logging.event_log {tmp_path / 'e.jsonl'} is for `walkaid run`: replay writes its event log to" in said
    assert not (tmp_path / "r.wav").exists() and not (tmp_path / "e.jsonl").exists()
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="walkaid.replay.replay"):  # the default config: no word (every demo)
        run_replay(walk, tmp_path / "out2", parse_config(""), model_path=str(tiny_model), progress=False, video=False)
    assert "is for `walkaid run`" not in caplog.text


def test_a_configs_circle_that_the_walks_own_camera_overrides_is_said_so(tmp_path, caplog):
    """Found by a walk-through: a caregiver trying another fisheye.radius_px on a recorded walk saw no effect and no
    word (the walk records the camera it was taken with, and that wins)."""
    import logging

    from walkaid.config import parse_config
    from walkaid.data.walk import CameraModel, TruthRow, WalkMeta
    from walkaid.data.walk_writer import WalkWriter
    from walkaid.replay.inputs import open_input
    from walkaid.replay.replay import walk_config

    meta = WalkMeta(fps=3.0, width_px=32, height_px=32, camera=CameraModel(radius_px=15.0), source="test", building="t")
    with WalkWriter(tmp_path / "walk", meta, video="png") as writer:
        writer.add(np.zeros((32, 32, 3), np.uint8), t_s=0.0, speed_mps=1.0, yaw_rate_rps=0.0, truth=TruthRow(traversable=True))
    walk = open_input(tmp_path / "walk")
    with caplog.at_level(logging.INFO, logger="walkaid.data.fisheye"):
        config = walk_config(parse_config("fisheye:\n  radius_px: 12\n  center_x_px: 15\n  lens: dual-left\n"), walk)
    assert (config.fisheye.radius_px, config.fisheye.center_x_px, config.fisheye.lens) == (15.0, 15.0, "single")
    assert ("read through the camera the walk records, not the config's fisheye.lens dual-left (the walk's: single), "
            "fisheye.radius_px 12.0 (the walk's: 15.0)") in caplog.text  # the centre the walk leaves unknown is the config's
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="walkaid.data.fisheye"):
        walk_config(parse_config("fisheye:\n  radius_px: 15\n"), walk)  # the same circle: no word
        # null, as `walkaid config default` writes it, is the default, not another circle (a walk-through found
        # "fisheye.radius_px None (the walk's: 15.0)")
        walk_config(parse_config("fisheye:\n  radius_px: null\n  center_x_px: null\n"), walk)
    assert "read through the camera" not in caplog.text


def test_the_video_shows_each_sound_while_it_plays_and_no_longer(tmp_path):
    """Found by a tester: a warning label stayed a whole second, past its sound (so a silent frame said
    WARNING), and the ready and fault sounds were never shown."""
    from walkaid.replay import video as video_module
    from walkaid.runtime.scheduler import Sound

    shown = []
    real = video_module.compose

    def recording(*args, **labels):
        shown.append((labels["t_s"], labels["sound"]))
        return real(*args, **labels)

    video = video_module.AnnotatedVideo(tmp_path / "v.mp4", 3.0, 0.45, 0.6, {Sound.HAZARD: 0.42, Sound.READY: 0.3})
    frame = np.zeros((32, 32, 3), np.uint8)
    try:
        video_module.compose = recording
        for t_s, sound in ((0.0, "ready"), (1.0 / 3, None), (13.0, "hazard"), (13 + 1 / 3, None), (13 + 2 / 3, None),
                           (14.0, "fault")):
            video.submit(frame, None, t_s=t_s, p=0.9, state="SAFE", sound=sound, truth=None)
        video.close()
    finally:
        video_module.compose = real
    assert shown == [(0.0, "ready"), (1 / 3, None), (13.0, "hazard"), (13 + 1 / 3, "hazard"), (13 + 2 / 3, None), (14.0, "fault")]
    assert (tmp_path / "v.mp4").stat().st_size > 0


def test_a_walk_with_hand_labels_only_is_scored_beside_the_labels_and_both_constant_answers(sim_walk, tiny_model, tmp_path):
    """Found by an audit: "per-frame accuracy against hand labels: 0.941" had no floor, though always traversable
    scored 0.693 there."""
    import shutil

    from walkaid.data.walk import LabelRow
    from walkaid.data.walk_writer import write_labels
    from walkaid.replay.report import console_summary

    walk = tmp_path / "walk"
    shutil.copytree(sim_walk, walk)
    (walk / "truth.csv").unlink()
    write_labels(walk, [LabelRow(f, f / 3.0, int(f % 4 != 0), "hand") for f in range(18)])  # 3 of 4 traversable
    summary = run_replay(walk, tmp_path / "out", WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False)
    pf, refs = summary["metrics"]["per_frame"], summary["references"]
    assert refs["oracle"]["per_frame"]["balanced_accuracy"] == refs["oracle"]["per_frame"]["accuracy"] == 1.0
    assert refs["always_unsafe"]["per_frame"]["balanced_accuracy"] == refs["never_unsafe"]["per_frame"]["balanced_accuracy"] == 0.5
    never, always = refs["never_unsafe"]["per_frame"]["accuracy"], refs["always_unsafe"]["per_frame"]["accuracy"]
    assert never > 0.6 and never + always == pytest.approx(1.0)  # "always traversable" looks good by accuracy alone
    lines = console_summary(summary, tmp_path / "out")
    assert f"per-frame balanced accuracy against {pf['frames']} hand labels: {pf['balanced_accuracy']:.3f}" in lines
    assert "  oracle (truth as p): 1.000 (accuracy 1.000)" in lines and "  always UNSAFE (p = 0): 0.500" in lines
    html = (tmp_path / "out" / "report.html").read_text()
    assert "Summary (hand labels" in html and "never UNSAFE (p = 1)" in html
    # labels of one class only: balanced accuracy is undefined, so the recall of that class, named (found by a review)
    write_labels(walk, [LabelRow(f, f / 3.0, 1, "hand") for f in range(18)])
    summary = run_replay(walk, tmp_path / "out", WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False,
                         force=True)
    lines = console_summary(summary, tmp_path / "out")
    assert "per-frame recall of traversable (the scored labels are all traversable) against 18 hand labels: " in lines
    assert "  never UNSAFE (p = 1): 1.000 (accuracy 1.000)" in lines and "  always UNSAFE (p = 0): 0.000 (accuracy 0.000)" in lines
    assert "recall of traversable (the scored labels are all traversable)" in (tmp_path / "out" / "report.html").read_text()
    # the floor then scores as the ceiling: said, beside the figures (found by a second review)
    assert any(line.startswith("NOTE: the scored labels hold one class only") for line in lines.splitlines())
    assert "the scored labels hold one class only" in (tmp_path / "out" / "report.html").read_text()


def test_labelled_frames_without_p_are_left_out_of_every_row_alike_and_counted():
    """Found by a review: the model was scored on the frames it answered, the references on every labelled frame,
    so a model that errored on the 10 blocked frames scored 1.0 "against 20 hand labels"."""
    from walkaid.replay.replay import hand_label_scores
    from walkaid.replay.report import console_summary

    labels = np.array([1] * 10 + [0] * 10 + [-1] * 4)
    p = np.array([0.9] * 10 + [np.nan] * 10 + [0.1] * 4)
    metrics, refs = hand_label_scores(p, labels)
    assert (metrics["per_frame"]["frames"], metrics["labelled_without_p"]) == (10, 10)
    assert {k: r["per_frame"]["frames"] for k, r in refs.items()} == dict.fromkeys(refs, 10)
    text = console_summary({"metrics": metrics, "references": refs, "kind": "walk", "ticks": 24, "inference_hz": 3.0,
                            "input": "walk"}, "out")
    assert any("against 10 hand labels" in line and "10 more labelled frames had no p" in line for line in text.splitlines()), text
    metrics, refs = hand_label_scores(np.full(24, np.nan), labels)  # nothing scored: said, not "nan" (found by a review)
    text = console_summary({"metrics": metrics, "references": refs, "kind": "walk", "ticks": 24, "inference_hz": 3.0,
                            "input": "walk"}, "out")
    assert "hand labels not scored: none of the 20 labelled frames had a p" in text and "nan" not in text, text
    from walkaid.replay.report import render_html

    page = render_html({"metrics": metrics, "references": refs, "kind": "walk", "ticks": 24, "inference_hz": 3.0,
                        "input": "walk", "hysteresis": dict(t_enter=0.45, t_exit=0.6, dwell_enter_s=0.6, dwell_exit_s=1.0),
                        "sounds": {}}, [])
    assert "Not scored: none of the 20 labelled frames had a p" in page and "one class only" not in page


class _SeesFrames:
    """A model that says "blocked" (p 0.1) on the frames it is told, else "clear" (p 0.95): replay's own scoring,
    not the network, under test."""

    input_size, channels = 8, 3

    def __init__(self, blocked: range):
        self.blocked, self.steps = blocked, 0

    def initial_state(self):
        return None

    def step(self, x, state):
        self.steps += 1
        return (0.1 if self.steps - 1 in self.blocked else 0.95), state, (0.0, 0.0, 0.0)


def test_the_models_own_warnings_and_false_alarms_are_scored(tmp_path):
    """Found by an audit: in every replay test the model was never UNSAFE, so its scoring was never exercised."""
    from .helpers import scripted_truth, write_scripted_walk

    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(120, [("a", 30, 50)]))
    # blocked as the hazard comes within the horizon (frame 39), and once more in clear walking later
    summary = run_replay(walk, tmp_path / "out", WalkaidConfig(), model=_SeesFrames(range(38, 52)), progress=False, video=False)
    m = summary["metrics"]
    assert (m["hazards_scored"], m["hazards_warned"], m["false_alarms"]) == (1, 1, 0) and m["lead_s_median"] > 1.5
    both = run_replay(walk, tmp_path / "out2", WalkaidConfig(), model=_SeesFrames([*range(38, 52), *range(90, 100)]),
                      progress=False, video=False)["metrics"]
    assert (both["hazards_warned"], both["false_alarms"]) == (1, 1) and 0 < both["clear_time_unsafe_fraction"] < 0.5
