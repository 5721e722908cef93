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
            "--train-minutes", "0.5", "--device", "cpu", "--jobs", "2", "--bring-back", str(tmp_path / "OUT")]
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
    back_names = [n.replace("/", "-") for n in summary["bring_back"]]
    back = sorted(p.name for p in (tmp_path / "OUT").iterdir())  # flat, few and small: what the device tool returns
    assert back == sorted(back_names) and len(back) <= 8
    assert all((tmp_path / "OUT" / n).stat().st_size < 16 * 2**20 for n in back)
    assert f"copied {', '.join(back_names)} into {tmp_path / 'OUT'}" in capsys.readouterr().out  # the names they have there
    assert main(argv) == 2  # never over an earlier run


def test_the_help_shows_both_commands_of_its_docstring_in_plain_text(capsys):
    with pytest.raises(SystemExit):
        main(["oneshot", "--help"])
    text = capsys.readouterr().out
    assert "``" not in text and "::" not in text  # no reStructuredText markup (found by a developer walk-through)
    assert "--device cuda --train-minutes 7" in text and "--preset tiny --walks 3" in text


def test_the_last_share_of_walks_is_at_hand_height():
    assert camera_heights(8, 0.25) == [1.0] * 6 + [1.3] * 2
    assert camera_heights(3, 0.0) == [1.0] * 3
    assert camera_heights(3, 1.0) == [1.3] * 3


@pytest.mark.parametrize("bad, names", [
    (["--hand-share", "1.5"], "--hand-share"),
    (["--first-seed", "7998"], "--first-seed"),  # 7998-8000: past 7999, the last seed below the tuning buildings
    (["--walks", "1000000000"], "--walks must be 3 (train, validation and test buildings) to 8000"),  # blamed --first-seed
    (["--view-fov", "5"], "--view-fov must be 10 to 180 degrees, got 5"),
    (["--view-pitch", "90"], "--view-pitch must be -60 to 80 degrees, got 90"),
    (["--threads", "100"], "--threads must be 1 to 64"),  # it used to fail at the training step, after simulating
    (["--size", "5"], "--size must be an even number of pixels from 32"),  # it failed at the dataset build
    (["--bring-back", "OUT"], "is --out itself; name another folder"),  # it failed copying a file onto itself, at the end
    (["--bring-back", "FILE/back"], "cannot be made, FILE is a file"),  # ... making it, at the end
])
def test_bad_options_are_refused_before_anything_is_simulated(tmp_path, capsys, monkeypatch, bad, names):
    def no_walks(*args, **kwargs):
        raise AssertionError("walks were simulated before the options were checked")

    monkeypatch.setattr("walkaid.train.oneshot.simulate_all", no_walks)
    out = tmp_path / "oneshot"
    (tmp_path / "a-file").write_text("kept")
    places = {"OUT": str(out), "FILE/back": str(tmp_path / "a-file" / "back"), "FILE": str(tmp_path / "a-file")}
    bad = [places.get(b, b) for b in bad]
    names = " ".join(places.get(n, n) for n in names.split(" "))
    assert main(["oneshot", "--out", str(out), "--preset", "tiny", "--walks", "3", *bad]) == 2
    err = capsys.readouterr().err
    assert names in err and "Traceback" not in err
    assert not (out / "walks").exists()


def test_a_preset_whose_model_could_not_come_back_is_refused_with_the_widest_that_fits(tmp_path, capsys):
    """The paper's 128 px, w = 64 model is a 64 MB file: a lent machine returns at most 16 MiB a file."""
    out = tmp_path / "oneshot"
    assert main(["oneshot", "--out", str(out), "--preset", "paper", "--device", "cpu"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "would be a 64 MB file" in err[0] and "w = 22 is the widest that fits" in err[0]
    assert not (out / "walks").exists()
    from walkaid.nets.info import count_params
    from walkaid.train.oneshot import MAX_MODEL_BYTES

    assert 4 * count_params(image_size=128, width=22) <= MAX_MODEL_BYTES < 4 * count_params(image_size=128, width=23)


def test_the_default_preset_is_one_whose_model_can_come_back(tmp_path):
    """Found by a helper: the default was the paper preset, so a plain `walkaid oneshot --out DIR` was refused."""
    from walkaid.train.config import preset
    from walkaid.train.oneshot import check_model_size

    from walkaid.cli import build_parser

    default = build_parser().parse_args(["oneshot", "--out", str(tmp_path / "oneshot")]).preset
    check_model_size(preset(default).model.model_dump(), default)  # does not raise
    assert preset(default).model.image_size == 128  # the paper's size, narrowed


def test_a_sigterm_while_simulating_ends_the_workers_too(tmp_path):
    """Found by a helper: the parent died of SIGTERM and its two workers ran on, writing walks, never exiting."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "oneshot-sigterm"
    process = subprocess.Popen([sys.executable, "-m", "walkaid", "oneshot", "--out", str(out), "--preset", "tiny",
                                "--walks", "6", "--seconds", "60", "--size", "96", "--jobs", "2", "--device", "cpu"],
                               stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (out / "walks").exists() and time.monotonic() < deadline:  # the workers have started
        time.sleep(0.1)
    process.send_signal(signal.SIGTERM)
    try:
        code = process.wait(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    stderr = process.stderr.read()
    assert code == 143 and "Traceback" not in stderr
    # found by a developer walk-through: the same command then refused the folder, and nothing had said what to do
    assert stderr.strip().splitlines()[-1] == (f"walkaid: interrupted (SIGTERM) while simulating: a simulation does not "
                                               f"resume; delete {out} and run the same command again"), stderr  # one line

    def still_running() -> list[str]:
        found = []
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                cmdline = open(f"/proc/{pid}/cmdline", "rb").read().decode(errors="replace")
            except OSError:
                continue
            if str(out) in cmdline and int(pid) != os.getpid():
                found.append(pid)
        return found

    deadline = time.monotonic() + 10
    while still_running() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert still_running() == []
