"""walkaid evaluate warnings: one tiny unseen building end to end, its reference rows, its refusals."""

from __future__ import annotations

import json

import pytest

from walkaid.cli import main
from walkaid.evaluate.warning_benchmark import ROWS, parse_seeds, seeds_text
from walkaid.errors import UserError


def test_the_model_row_is_the_models_own(tmp_path):
    """Found by an audit: the tiny model is never UNSAFE, so a model row that was the never-UNSAFE floor's passed.
    A model whose p is always near 0 must score exactly as the always-UNSAFE floor, through the same loop."""
    import torch

    from walkaid.export.frames import generated_frames
    from walkaid.export.script import export_model
    from walkaid.export.untrained import untrained_nets

    nets = untrained_nets(image_size=32, width=8, seed=0)
    with torch.no_grad():
        nets["temporal"].out.weight.zero_()
        nets["temporal"].out.bias.fill_(-9.0)  # p = 0.0001 whatever it sees
    blocked = tmp_path / "blocked.fp32.pt"
    export_model(nets, blocked, generated_frames(nets["gen"], calibration=4, verification=4), precision="fp32",
                 meta={"untrained": True})
    out = tmp_path / "warnings"
    assert main(["evaluate", "warnings", "--model", str(blocked), "--seeds", "9009", "--seconds", "40", "--out", str(out),
                 "--jobs", "1"]) == 0
    results = json.loads((out / "results.json").read_text())
    model, always = results["model"], results["always_unsafe"]
    for key in ("hazards_warned", "walls_warned", "false_alarms", "clear_time_unsafe_fraction", "lead_s_median"):
        assert model[key] == always[key], key
    assert model["hazards_warned"] >= 1 and model["clear_time_unsafe_fraction"] == 1.0


def test_one_walk_end_to_end_with_the_floor_and_the_ceiling(tmp_path, tiny_model, capsys):
    out = tmp_path / "warnings"
    argv = ["evaluate", "warnings", "--model", str(tiny_model), "--seeds", "9009", "--seconds", "40", "--out", str(out),
            "--jobs", "1"]
    assert main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert set(ROWS) <= set(results) and list(results["per_building"]) == ["9009"]
    for row in ROWS:
        for key in ("hazards_scored", "hazards_warned", "warned_fraction", "lead_s_median", "walls_scored",
                    "walls_warned_fraction", "clear_walking_min", "false_alarms_per_10min", "clear_time_unsafe_fraction"):
            assert key in results[row] and key in results["per_building"]["9009"][row]
        assert "per_type" in results[row]
    oracle, always, never = results["oracle"], results["always_unsafe"], results["never_unsafe"]
    # a walk with something to warn of (found by an audit: seed 9005's 40 s held no hazard and no wall)
    assert oracle["hazards_scored"] >= 1 and oracle["walls_scored"] >= 1 and always["hazards_warned"] >= 1
    assert oracle["clear_walking_min"] > 0.1
    assert oracle["false_alarms"] == 0 and oracle["clear_time_unsafe_fraction"] == 0
    assert oracle["per_frame"]["balanced_accuracy"] == 1.0
    assert always["clear_time_unsafe_fraction"] == 1.0
    assert never["hazards_warned"] == 0 and never["walls_warned"] == 0
    assert oracle["hazards_warned"] == oracle["hazards_scored"] and oracle["walls_warned"] == oracle["walls_scored"]
    md = (out / "results.md").read_text()
    assert "oracle (truth as p)" in md and md.startswith("# Warnings in time on 1 building\n")
    # 40 s hold well under 5 min of clear walking: found by a tester, the rates were printed as if they meant much
    assert f"Only {oracle['clear_walking_min']:.1f} min of clear walking in all: one false alarm is" in md
    # found by an audit: the per-building rows gave the model's false alarms with no floor beside them
    seed = results["seeds"][0]
    always_fa = results["per_building"][str(seed)]["always_unsafe"]["false_alarms_per_10min"]
    row = next(line for line in md.splitlines() if line.startswith(f"| {seed} |"))
    assert "(model / always UNSAFE)" in md and f" / {always_fa:.2f} |" in row and row.endswith(" / 100.0% |")
    # where it sees: the oracle calls every frame within the horizon blocked and none beyond; the floors all or none
    bands = list(oracle["per_distance"])
    seen = {row: [results[row]["per_distance"][b]["called_blocked_fraction"] for b in bands if results[row]["per_distance"][b]["frames"]]
            for row in ("oracle", "always_unsafe", "never_unsafe")}
    near = [b for b in bands[:5] if oracle["per_distance"][b]["frames"]]
    assert seen["oracle"] == [1.0] * len(near) + [0.0] * (len(seen["oracle"]) - len(near))
    assert set(seen["always_unsafe"]) == {1.0} and set(seen["never_unsafe"]) == {0.0}
    assert "## Where it sees" in (out / "results.md").read_text()
    assert (out / "results.png").read_bytes()[:4] == b"\x89PNG"
    assert "walkaid evaluate warnings" in results["command"]
    printed = capsys.readouterr().out
    assert "always UNSAFE" in printed
    # The walk is cached: a second run reads it (and the model's p) instead of simulating again.
    walks = list((tmp_path / "cache" / "warnings").iterdir())
    assert len(walks) == 1
    assert main(argv) == 0


@pytest.mark.parametrize("text, seeds", [("9001-9003", [9001, 9002, 9003]), ("4,7", [4, 7]), ("12", [12])])
def test_seed_ranges(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["1,,2", "1,2,", ",1", "1, ,2"])
def test_an_empty_seed_in_a_list_is_refused_not_skipped(text):
    with pytest.raises(UserError, match="an empty item in the list"):
        parse_seeds(text)


@pytest.mark.parametrize("seeds, text", [([9001, 9002, 9003], "9001-9003"), ([1001, 1006, 1007], "1001,1006,1007"), ([12], "12")])
def test_results_name_the_seeds_as_given(seeds, text):
    assert seeds_text(seeds) == text and parse_seeds(text) == seeds


@pytest.mark.parametrize("extra, words", [
    (["--seeds", "9-3"], "--seeds"),
    (["--seeds", "x"], "--seeds"),
    (["--seeds", "9001,9002,9001"], "9001 given more than once"),  # found by a helper: the building counted twice
    ([], "needs --seeds"),
    (["--seeds", "1", "--seconds", "5"], "--seconds"),
    (["--seeds", "1", "--camera-height", "3"], "--camera-height"),
    (["--seeds", "1", "--model", "/no/such/model.pt"], "model.pt"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, extra, words):
    assert main(["evaluate", "warnings", "--out", str(tmp_path / "o"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0]
    assert not (tmp_path / "o").exists()
