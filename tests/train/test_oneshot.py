"""walkaid oneshot on the CPU with the tiny preset: simulate, build, train, export, end to end."""

from __future__ import annotations

import json

from walkaid.cli import main
from walkaid.runtime.model import load_model
from walkaid.train.oneshot import TIME_SHARES, boxed_config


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
    for name in summary["bring_back"]:
        assert (out / name).is_file(), name
    assert "bring back" in capsys.readouterr().out
    assert main(argv) == 2  # never over an earlier run
