"""`walkaid train` through the CLI: the tiny pipeline end to end, interruption, bad input."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from walkaid.checkpoint import load_checkpoint, load_nets
from walkaid.cli import main

from .helpers import make_dataset


def test_tiny_pipeline_end_to_end(tiny_data, tmp_path, capsys):
    run = tmp_path / "run"
    started = time.monotonic()
    assert main(["train", "all", "--config", "tiny", "--data", str(tiny_data), "--out", str(run), "--no-progress"]) == 0
    wall_s = time.monotonic() - started
    summary = json.loads((run / "summary.json").read_text())
    variants = summary["accuracy"]
    assert {f"GONet {k}" for k in ("R", "D", "F", "R+D", "D+F", "R+F", "R+D+F")} | {"GONet+T"} <= set(variants)
    ablations = json.loads((run / "classifier.json").read_text())["ablations"]
    assert all(variants[f"GONet {k}"]["test"] == r["test_accuracy"] for k, r in ablations.items())  # the stages' own numbers
    assert summary["epsilon"] == json.loads((run / "reannotate.json").read_text())["epsilon"]
    assert len(summary["lambda_sweep"]) == 3
    assert summary["data_fingerprint"] == json.loads((tiny_data / "dataset.json").read_text())["fingerprint"]
    assert set(summary["stage_wall_s"]) == {"gan", "invgen", "classifier", "reannotate", "temporal"}
    assert "| GONet+T |" in (run / "summary.md").read_text()
    floors = summary["floors_and_ceiling"]  # beside the variants, on the same frames
    free, blocked = floors["always traversable (floor)"], floors["always blocked (floor)"]
    assert 0 < free["val"] < 1 and free["val"] + blocked["val"] == pytest.approx(1.0)
    assert floors["the labels (ceiling)"] == {"val": 1.0, "test": 1.0, "val_balanced": 1.0, "test_balanced": 1.0}
    assert free["val_balanced"] == blocked["val_balanced"] == 0.5  # balanced accuracy: no constant answer games it
    variant = summary["balanced_accuracy"][summary["temporal"]["variant"]]
    assert 0 <= variant["val"] <= 1 and "| val balanced | test balanced |" in (run / "summary.md").read_text()
    assert "| always traversable (floor) |" in (run / "summary.md").read_text()
    assert "| a constant residual (floor) | | | 0.5 | 0.5 | |" in (run / "summary.md").read_text()  # beside the sweep's AUCs
    assert set(load_nets(run / "gonet-t.ckpt")) == {"gen", "invgen", "dis", "temporal"}
    chosen = load_checkpoint(run / "checkpoints" / "invgen.ckpt")["invgen_lambda"]
    assert load_checkpoint(run / "gonet-t.ckpt")["invgen_lambda"] == chosen  # walkaid adapt fine-tunes with it
    assert set(load_nets(run / "gonet.ckpt")) == {"gen", "invgen", "dis", "classifier"}
    stage_steps = {stage: load_checkpoint(run / "checkpoints" / f"{stage}.ckpt")["step"] for stage in ("gan", "invgen", "temporal")}
    assert all(stage_steps.values()) and load_checkpoint(run / "gonet-t.ckpt")["stage_steps"] == stage_steps  # not one made-up step 0
    assert "step" not in load_checkpoint(run / "gonet.ckpt") and "temporal" not in load_checkpoint(run / "gonet.ckpt")["stage_steps"]
    assert (run / "config.yaml").is_file() and (run / "samples" / "gan-epoch000.png").is_file()
    print(f"tiny pipeline wall time {wall_s:.1f} s")

    # a complete run resumed is a quick no-op that keeps its results
    before = (run / "gonet-t.ckpt").stat().st_mtime_ns, load_checkpoint(run / "checkpoints" / "gan.ckpt")["step"]
    assert main(["train", "all", "--resume", str(run), "--no-progress"]) == 0
    assert load_checkpoint(run / "checkpoints" / "gan.ckpt")["step"] == before[1]
    assert "done" in capsys.readouterr().out


def test_sigterm_saves_a_checkpoint_and_resume_finishes(tiny_data, tmp_path):
    cfg = tmp_path / "long.yaml"
    cfg.write_text("preset: tiny\ngan: {epochs: 500}\ncheckpoint: {every_steps: 100000}\n")
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "walkaid", "train", "gan", "--config", str(cfg), "--data", str(tiny_data), "--out", str(run), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    log = run / "logs" / "gan.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (log.is_file() and len(log.read_text().splitlines()) > 10):
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err  # 128 + SIGTERM, as every command exits (an interruption audit: it was 130)
    assert f"--resume {run}" in err
    payload = load_checkpoint(run / "checkpoints" / "gan.ckpt")
    assert not payload["complete"] and payload["step"] >= 10
    logged = len(log.read_text().splitlines()) - 1
    assert payload["step"] == logged  # nothing done after the last checkpoint was lost

    # Two more epochs than the interrupted one: the signal may land on an epoch's last step.
    (run / "config.yaml").write_text((run / "config.yaml").read_text().replace("epochs: 500", f"epochs: {payload['epoch'] + 2}", 1))
    lines = log.read_text().splitlines()  # as if a kill -9 had come 3 steps after the checkpoint
    last = lines[-1].split(",")
    log.write_text("\n".join(lines + [",".join([str(payload["step"] + k)] + last[1:]) for k in (1, 2, 3)]) + "\n")
    assert main(["train", "gan", "--resume", str(run), "--no-progress"]) == 0
    done = load_checkpoint(run / "checkpoints" / "gan.ckpt")
    assert done["complete"] and done["step"] > payload["step"]
    steps = [int(line.split(",")[0]) for line in log.read_text().splitlines()[1:]]
    assert steps == list(range(1, done["step"] + 1))  # each step once: what came after the checkpoint was dropped


def _bad(tmp_path, *argv):
    out = tmp_path / "out"
    code = main(["train", *argv, "--out", str(out), "--no-progress"])
    assert not out.exists(), "bad input must not create the run directory"
    return code


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("walkaid: error: ") and "\n" not in err and "Traceback" not in err
    return err


def test_missing_dataset(tmp_path, capsys):
    assert _bad(tmp_path, "all", "--config", "tiny", "--data", str(tmp_path / "nope")) == 2
    assert "no such dataset folder" in _error_line(capsys)


def _variant(tmp_path, name, edit=None, **kwargs):
    root = make_dataset(tmp_path / name, walks={"train": 3, "val": 1, "test": 1}, frames_per_walk=20, **kwargs)
    for split in ("train", "val", "test"):
        if edit:
            edit(root / split)
    return root


def test_no_positives(tmp_path, capsys):
    data = _variant(tmp_path, "nopos", lambda d: np.save(d / "auto_positive.npy", np.zeros(len(np.load(d / "auto_positive.npy")), bool)))
    assert _bad(tmp_path, "all", "--config", "tiny", "--data", str(data)) == 2
    assert "auto_positive" in _error_line(capsys)


def test_hand_labels_of_one_class_only(tmp_path, capsys):
    def one_class(d):
        h = np.load(d / "hand_label.npy")
        np.save(d / "hand_label.npy", np.where(h >= 0, 1, -1).astype(np.int8))

    data = _variant(tmp_path, "oneclass", one_class)
    assert _bad(tmp_path, "all", "--config", "tiny", "--data", str(data)) == 2
    assert "both classes" in _error_line(capsys)


def test_model_larger_than_the_data(tiny_data, tmp_path, capsys):
    assert _bad(tmp_path, "gan", "--config", "paper", "--data", str(tiny_data)) == 2
    assert "32 px" in _error_line(capsys)
    small = make_dataset(tmp_path / "small", size=30)  # `dataset build --size 30` is allowed; no model is that small
    assert _bad(tmp_path, "gan", "--config", "tiny", "--data", str(small)) == 2
    line = _error_line(capsys)
    assert "build the dataset at 32 px or more" in line and "<= 30" not in line  # it advised a size the config refuses


def test_model_for_other_channels(tiny_data, tmp_path, capsys):
    cfg = tmp_path / "stereo.yaml"
    cfg.write_text("preset: tiny\nmodel: {channels: 6}\n")
    assert _bad(tmp_path, "gan", "--config", str(cfg), "--data", str(tiny_data)) == 2
    assert "channels" in _error_line(capsys)


def test_a_resumed_run_refuses_another_dataset(tiny_data, tmp_path, capsys):
    """It used to train the GAN on the other dataset, then fail at the next stage: the run was corrupted."""
    from .helpers import tiny_context

    run = tmp_path / "run"
    tiny_context(run, tiny_data)  # a run started on tiny_data, nothing trained yet
    other = make_dataset(tmp_path / "other", seed=1)
    assert main(["train", "gan", "--resume", str(run), "--data", str(other), "--no-progress"]) == 2
    line = _error_line(capsys)
    assert f"--data {other}" in line and "a run trains on one dataset" in line
    assert not (run / "checkpoints").exists() or not any((run / "checkpoints").iterdir())


def test_threads_beyond_what_torch_takes_are_refused(tiny_data, tmp_path, capsys):
    assert _bad(tmp_path, "gan", "--config", "tiny", "--data", str(tiny_data), "--threads", "100000") == 2
    assert "--threads must be 1 to 64" in _error_line(capsys)


def test_a_stage_after_gan_needs_a_run(tiny_data, tmp_path, capsys):
    assert _bad(tmp_path, "invgen", "--config", "tiny", "--data", str(tiny_data)) == 2
    assert "--resume" in _error_line(capsys)


def test_larger_stereo_dataset_is_resized_to_the_model(tmp_path):
    """A 64 px, 6-channel dataset feeds the 32 px tiny model (area interpolation, per camera)."""
    from walkaid.train.data import load_images, open_dataset

    data = make_dataset(tmp_path / "big", size=64, channels=6, walks={"train": 2, "val": 1, "test": 1}, frames_per_walk=20)
    cfg = tmp_path / "short.yaml"
    cfg.write_text("preset: tiny\ngan: {epochs: 1}\n")
    assert main(["train", "gan", "--config", str(cfg), "--data", str(data), "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    gen = load_nets(tmp_path / "run" / "checkpoints" / "gan.ckpt")["gen"]
    assert (gen.cfg.image_size, gen.cfg.channels) == (32, 6)
    split = open_dataset(data).splits["train"]
    small = load_images(split, np.array([3, 1]), 32).numpy()
    assert small.shape == (2, 6, 32, 32)
    expected = split.images[1].reshape(32, 2, 32, 2, 6).mean(axis=(1, 3))  # area = 2x2 mean
    assert np.abs(small[1].transpose(1, 2, 0) - expected).max() <= 1


def test_print_preset_is_an_editable_yaml(capsys, tmp_path):
    assert main(["train", "--print-preset", "cpu"]) == 0
    text = capsys.readouterr().out
    assert "image_size: 64" in text and "max_minutes" in text and text.startswith("#")
    (tmp_path / "cpu.yaml").write_text(text)
    from walkaid.train.config import load_train_config, preset

    assert load_train_config(str(tmp_path / "cpu.yaml")) == preset("cpu")
    # with --out it used to print and ignore the folder, as if a run had been started there
    assert main(["train", "--print-preset", "tiny", "--out", str(tmp_path / "run")]) == 2
    assert "--print-preset only prints a preset's YAML" in capsys.readouterr().err and not (tmp_path / "run").exists()


def test_an_empty_array_file_is_one_line(tiny_data, tmp_path, capsys):
    """Found by a helper: a 0-byte .npy gave an EOFError traceback."""
    import shutil

    data = tmp_path / "data"
    shutil.copytree(tiny_data, data)
    (data / "train" / "frame.npy").write_bytes(b"")
    assert _bad(tmp_path, "all", "--config", "tiny", "--data", str(data)) == 2
    assert "frame.npy: not a .npy file (no NumPy header: empty" in _error_line(capsys)


def test_a_damaged_run_json_is_one_line(tiny_data, tmp_path, capsys):
    from .helpers import tiny_context

    run = tmp_path / "run"
    tiny_context(run, tiny_data)
    (run / "run.json").write_text("{")
    assert main(["train", "gan", "--resume", str(run), "--no-progress"]) == 2
    assert "run.json: damaged" in _error_line(capsys)


def test_a_resumed_run_refuses_other_network_sizes_in_one_line(tiny_data, tmp_path, capsys):
    """The help says to edit config.yaml to change a resumed run; a changed width gave a size-mismatch traceback."""
    import re

    run = tmp_path / "run"
    assert main(["train", "gan", "--config", "tiny", "--data", str(tiny_data), "--out", str(run), "--no-progress"]) == 0
    capsys.readouterr()
    config = (run / "config.yaml").read_text()
    width = int(re.search(r"^  width: (\d+)$", config, re.M).group(1))
    (run / "config.yaml").write_text(config.replace(f"  width: {width}\n", f"  width: {2 * width}\n"))
    assert main(["train", "invgen", "--resume", str(run), "--no-progress"]) == 2
    assert f"model.width: {width} there, {2 * width} in config.yaml" in _error_line(capsys)


def test_a_resumed_run_refuses_a_dataset_whose_arrays_changed(tiny_data, tmp_path, capsys):
    """Found by a helper: zeroed images passed, since the fingerprint was read from dataset.json, never recomputed."""
    import shutil

    from .helpers import tiny_context

    data = tmp_path / "data"
    shutil.copytree(tiny_data, data)
    run = tmp_path / "run"
    tiny_context(run, data)
    images = np.load(data / "train" / "images.npy")
    np.save(data / "train" / "images.npy", np.zeros_like(images))
    assert main(["train", "gan", "--resume", str(run), "--no-progress"]) == 2
    assert "its arrays changed since it was built" in _error_line(capsys)


def test_a_run_whose_dataset_moved_says_so_and_remembers_the_new_place(tiny_data, tmp_path, capsys):
    import shutil

    from .helpers import tiny_context

    data, moved, run = tmp_path / "data", tmp_path / "elsewhere", tmp_path / "run"
    shutil.copytree(tiny_data, data)
    tiny_context(run, data)
    data.rename(moved)
    assert main(["train", "gan", "--resume", str(run), "--no-progress"]) == 2
    assert f"started on the dataset {data}, which is no longer there" in _error_line(capsys)
    assert main(["train", "gan", "--resume", str(run), "--data", str(moved), "--no-progress"]) == 0
    assert json.loads((run / "run.json").read_text())["dataset"] == str(moved.resolve())


def test_a_resumed_run_refuses_an_edited_lambda_sweep_in_one_line(tiny_data, tmp_path, capsys):
    """Found by a helper: an edit to invgen.lambdas after the sweep was silently ignored (the sweep's checkpoints
    are kept by position, so the old lambdas' results were reported as the new ones')."""
    run = tmp_path / "run"
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text("preset: tiny\ninvgen: {lambdas: [0.0, 0.3], sweep_epochs: 1, epochs: 1}\n")
    assert main(["train", "gan", "--config", str(cfg), "--data", str(tiny_data), "--out", str(run), "--no-progress"]) == 0
    assert main(["train", "invgen", "--resume", str(run), "--no-progress"]) == 0
    capsys.readouterr()
    config = (run / "config.yaml").read_text()
    assert "lambdas: [0.0, 0.3]\n" in config
    (run / "config.yaml").write_text(config.replace("lambdas: [0.0, 0.3]\n", "lambdas: [0.0, 0.1]\n"))
    assert main(["train", "invgen", "--resume", str(run), "--no-progress"]) == 2
    assert "invgen-sweep1.ckpt: trained with lambda 0.3, but invgen.lambdas in config.yaml now gives it 0.1" in _error_line(capsys)


def test_train_help_names_every_preset(capsys):
    """Found by a helper: --help said "tiny, cpu, paper" while the gpu preset existed."""
    from walkaid.train.commands import PRESET_NAMES
    from walkaid.train.config import PRESETS

    assert sorted(PRESET_NAMES) == sorted(PRESETS)
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    out = capsys.readouterr().out
    assert all(name in out for name in PRESETS)


def test_resuming_a_folder_that_does_not_exist_says_so(tmp_path, capsys):
    """Found by a developer walk-through: --resume runs/nope said "not a walkaid training run (no config.yaml / run.json)"."""
    nope = tmp_path / "runs" / "nope"
    assert main(["train", "all", "--resume", str(nope), "--no-progress"]) == 2
    assert f"{nope}: no such folder" in _error_line(capsys)
    assert not (tmp_path / "runs").exists()


def test_a_resumed_run_refuses_another_dataset_set_in_its_config_yaml(tiny_data, tmp_path, capsys):
    """Found by a developer walk-through: --resume says to edit RUN/config.yaml to change a resumed run, but a dataset:
    edited there was silently ignored (it trained on run.json's dataset), while --data OTHER is refused."""
    import shutil

    from .helpers import tiny_context

    run = tmp_path / "run"
    tiny_context(run, tiny_data, {"dataset": str(tmp_path / "the-configs-own")})  # started with --data tiny_data
    config = (run / "config.yaml").read_text()
    other = make_dataset(tmp_path / "other", seed=1)
    for dataset, says in ((other, f"{run}/config.yaml: dataset: {other} is dataset "),
                          (tmp_path / "nope", f"{run}/config.yaml: dataset: {tmp_path / 'nope'}: no such dataset folder")):
        (run / "config.yaml").write_text(config.replace(str(tmp_path / "the-configs-own"), str(dataset)))
        assert main(["train", "gan", "--resume", str(run), "--no-progress"]) == 2
        line = _error_line(capsys)
        assert says in line and f"set dataset: back to {tmp_path / 'the-configs-own'}" in line, line
    assert not (run / "checkpoints").exists() or not any((run / "checkpoints").iterdir())
    (run / "config.yaml").write_text(config)  # unedited, it names the dataset --data overrode: the run goes on
    assert main(["train", "gan", "--resume", str(run), "--no-progress"]) == 0
    moved = tmp_path / "moved"  # the same data elsewhere is taken, as --data takes it, and remembered
    shutil.copytree(tiny_data, moved)
    (run / "config.yaml").write_text(config.replace(str(tmp_path / "the-configs-own"), str(moved)))
    assert main(["train", "gan", "--resume", str(run), "--no-progress"]) == 0
    assert json.loads((run / "run.json").read_text())["dataset"] == str(moved.resolve())


def test_a_new_run_needs_out_and_writes_nothing_into_the_current_folder(tiny_data, tmp_path, monkeypatch, capsys):
    """Found by a developer walk-through: `walkaid train all` without --out made runs/<timestamp>-all in the current
    folder, against the rule that nothing is written there unless asked."""
    monkeypatch.chdir(tmp_path)
    for stage in ("all", "gan"):
        assert main(["train", stage, "--config", "tiny", "--data", str(tiny_data), "--no-progress"]) == 2
        assert "a new run needs --out RUN_DIR" in _error_line(capsys)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    assert "default: runs/" not in capsys.readouterr().out
