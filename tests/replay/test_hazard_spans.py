"""A recorded walk with a caregiver's hazards.csv (no truth.csv) is scored by replay and tune."""

import json

import cv2
import numpy as np

from walkaid.cli import main
from walkaid.config import WalkaidConfig
from walkaid.replay import tune

from .helpers import scripted_truth, write_scripted_walk


def caregivers_walk(tmp_path):
    """The scripted walk of the tune tests, its truth.csv replaced by the spans a caregiver would write."""
    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(36, [("a", 6, 21)]))
    truth = tune.open_input(walk).truth
    blocked = truth["t_s"][truth["corridor_distance_m"] <= 4.5]
    (walk / "truth.csv").unlink()
    # in the way from the first blocked frame; 1 m ahead at frame 20
    (walk / "hazards.csv").write_text(f"start_s,end_s,what\n{blocked[0]:.3f},{20 / 3:.3f},box\n")
    return walk


def test_replay_scores_the_caregivers_spans(tmp_path, tiny_model):
    from walkaid.replay.replay import run_replay

    walk = caregivers_walk(tmp_path)
    run_replay(walk, tmp_path / "out", WalkaidConfig(), model_path=str(tiny_model), video=False, report=False, progress=False)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["truth_source"] == "caregiver"
    assert summary["metrics"]["hazards_scored"] == 1 and summary["metrics"]["per_type"]["box"]["scored"] == 1


def test_tune_accepts_a_walk_with_hazard_spans_and_refuses_one_without(tmp_path, tiny_model, capsys):
    walk = caregivers_walk(tmp_path)
    assert main(["tune", "--walks", str(walk), "--model", str(tiny_model), "--out", str(tmp_path / "tuned.yaml")]) == 0
    assert "recommended" in capsys.readouterr().out
    (walk / "hazards.csv").unlink()
    assert main(["tune", "--walks", str(walk), "--model", str(tiny_model), "--out", str(tmp_path / "again.yaml")]) == 2
    assert "no truth.csv or hazards.csv" in capsys.readouterr().err
    frames = tmp_path / "frames"  # found by a walk-through: a video or image folder was told it had no truth.csv
    frames.mkdir()
    cv2.imwrite(str(frames / "0.png"), np.zeros((32, 32, 3), np.uint8))
    assert main(["tune", "--walks", str(frames), "--model", str(tiny_model), "--out", str(tmp_path / "again.yaml")]) == 2
    assert f"{frames}: a folder of images carries no truth to score against; record it as a walk (walkaid run " \
           f"--camera {frames} --record WALK) and put a hazards.csv in WALK" in capsys.readouterr().err


def test_a_span_too_short_to_warn_of_is_named_not_dropped_in_silence(tmp_path, tiny_model, capsys):
    """Found by a README walk-through: a span noted half a second late (in the way under 2.5 s before its end)
    left the score as "0 of 0" with no word on the console."""
    walk = caregivers_walk(tmp_path)
    (walk / "hazards.csv").write_text(f"start_s,end_s,what\n{14 / 3:.3f},{20 / 3:.3f},box\n")  # 2 s before the 1 m line
    assert main(["replay", str(walk), "--model", str(tiny_model), "--out", str(tmp_path / "out"), "--no-video"]) == 0
    printed = capsys.readouterr().out
    assert "hazards warned in time (1.5 s before 1 m): 0 of 0" in printed
    line = next(x for x in printed.splitlines() if x.startswith("not scored:"))
    assert line.startswith("not scored: 1 in the way less than 2.5 s before the 1 m line, too late for any warning: box-1 (")
    assert line.endswith("in a hazards.csv, start a span when the thing came into the way, about 4.5 m ahead")
    # tune: the walk's only hazard is not scored, so there is nothing to tune for, and the line says why
    assert main(["tune", "--walks", str(walk), "--model", str(tiny_model), "--out", str(tmp_path / "tuned.yaml")]) == 2
    err = capsys.readouterr().err
    assert "nothing to tune for" in err and f"{walk}: not scored: 1 in the way less than 2.5 s before the 1 m line" in err
    # beside a walk that has one, the tune goes on and names it once
    other = caregivers_walk(tmp_path / "other")
    assert main(["tune", "--walks", str(walk), str(other), "--model", str(tiny_model), "--out", str(tmp_path / "t.yaml")]) == 0
    printed = capsys.readouterr().out
    assert printed.count(f"{walk}: not scored: 1 in the way") == 1 and "1 hazard encounters" in printed
