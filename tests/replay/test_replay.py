"""Replay of a small simulated walk through the live loop, with the exporter's untrained model."""

from __future__ import annotations

import csv
import json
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
    run_replay(sim_walk, again, WalkaidConfig(), model_path=str(tiny_model), progress=False, force=True)
    for name in ("timeline.csv", "events.jsonl"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name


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


def test_the_report_says_why_a_hazard_was_missed():
    """As the console does: '(p never below 0.5)' beside the missed hazard, not just that it was missed."""
    from walkaid.replay.report import _thumbnail_requests

    metrics = {"definitions": {"lead_s": 1.5, "critical_m": 1.0},
               "missed": [{"crossing_t_s": 5.0, "hazard_type": "box", "hazard_id": "box-1", "missed_because": "unseen"}]}
    events = _thumbnail_requests({"t_s": np.arange(0, 10, 1 / 3)}, metrics)
    assert events[0]["text"] == "box box-1: not warned 1.5 s before the walker was within 1 m of it (p never below 0.5)"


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
    assert r["never_unsafe"]["hazards_warned"] == 0 and r["never_unsafe"]["per_frame"]["state_accuracy"] == 0.5
    printed = console_summary(summary, tmp_path / "out")
    assert "oracle (truth as p): 1 of 1 warned" in printed and "never UNSAFE (p = 1): 0 of 1 warned" in printed
    html = (tmp_path / "out" / "report.html").read_text()
    assert all(name in html for name in ("this model", "oracle (truth as p)", "always UNSAFE (p = 0)", "never UNSAFE (p = 1)"))
