"""walkaid oneshot on the CPU with the tiny preset: simulate, build, train, export, end to end."""

from __future__ import annotations

import json

import pytest
import yaml

from walkaid.cli import main
from walkaid.runtime.model import load_model
from walkaid.train.oneshot import TIME_SHARES, boxed_config, camera_heights


def test_the_time_boxes_split_the_training_minutes():
    cfg = boxed_config("paper", 10.0)
    assert cfg["gan"]["max_minutes"] == 10.0 * TIME_SHARES["gan"]
    assert cfg["invgen"]["max_minutes"] + 3 * cfg["invgen"]["sweep_max_minutes"] + cfg["gan"]["max_minutes"] \
        + cfg["temporal"]["max_minutes"] <= 10.0
    assert cfg["model"]["image_size"] == 128


def test_end_to_end_on_the_cpu(tmp_path, capsys):
    out = tmp_path / "oneshot"
    argv = ["oneshot", "--out", str(out), "--preset", "tiny", "--walks", "3", "--seconds", "40", "--size", "96",
            "--train-minutes", "0.5", "--device", "cpu", "--jobs", "2"]
    assert main(argv) == 0
    summary = json.loads((out / "oneshot.json").read_text())
    assert set(summary["steps_s"]) >= {"simulate", "dataset", "train", "export_fp32"}
    model = load_model(out / "gonet-t.fp32.pt")
    assert model.input_size == 32
    assert model.info.view == {"fov_deg": 70.0, "pitch_deg": 20.0}  # the shipped model's view, not the whole lens
    heights = [yaml.safe_load((out / "walks" / f"w{1001 + i}" / "walk.yaml").read_text())["camera_height_m"] for i in range(3)]
    assert heights == [1.0, 1.0, 1.3] and summary["hand_walks"] == 1
    for name in summary["bring_back"]:
        assert (out / name).is_file(), name
    assert "bring back" in capsys.readouterr().out
    assert main(argv) == 2  # never over an earlier run


def test_the_last_share_of_walks_is_at_hand_height():
    assert camera_heights(8, 0.25) == [1.0] * 6 + [1.3] * 2
    assert camera_heights(3, 0.0) == [1.0] * 3
    assert camera_heights(3, 1.0) == [1.3] * 3


@pytest.mark.parametrize("bad, names", [
    (["--hand-share", "1.5"], "--hand-share"),
    (["--first-seed", "7998"], "--first-seed"),  # 7998-8000: past 7999, the last seed below the tuning buildings
    (["--view-fov", "5"], "--view-fov 5"),
    (["--threads", "100"], "--threads must be 1 to 64"),  # it used to fail at the training step, after simulating
])
def test_bad_options_are_refused_before_anything_is_simulated(tmp_path, capsys, bad, names):
    out = tmp_path / "oneshot"
    assert main(["oneshot", "--out", str(out), "--preset", "tiny", "--walks", "3", *bad]) == 2
    err = capsys.readouterr().err
    assert names in err and "Traceback" not in err
    assert not (out / "walks").exists()
