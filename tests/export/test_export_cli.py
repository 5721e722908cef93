"""`walkaid export` end to end: run directory + dataset -> verified file; refusals write nothing."""

import json
import os
import shutil

import numpy as np
import pytest
import torch

from walkaid.checkpoint import save_checkpoint
from walkaid.cli import main
from walkaid.errors import UserError
from walkaid.modelfile import load_exported, read_metadata
from walkaid.export.script import export_model, weights_sha256

from .tiny_gonet import synthetic_images


@pytest.fixture(scope="module")
def run_dir(tiny_nets, tmp_path_factory):
    run = tmp_path_factory.mktemp("run")
    nets = {name: (name, net) for name, net in tiny_nets.items()}
    save_checkpoint(run / "gonet-t.ckpt", stage="temporal", nets=nets, data_fingerprint="abc123", step=7,
                    train_config={"thresholds": {"t_enter": 0.4, "t_exit": 0.65}})  # fmt: skip
    return run


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A dataset at 48 px (the model is 32 px: frames are resized)."""
    root = tmp_path_factory.mktemp("data")
    (root / "dataset.json").write_text(json.dumps({"format": "walkaid-dataset/1", "image_size": 48, "channels": 3,
                                                   "layout": "mono", "fingerprint": "data-fp"}))  # fmt: skip
    train = np.concatenate([synthetic_images(6, False, 20, 48), synthetic_images(6, True, 21, 48)])
    val = np.concatenate([synthetic_images(6, False, 22, 48), synthetic_images(6, True, 23, 48)])
    for split, images in (("train", train), ("val", val)):
        (root / split).mkdir()
        np.save(root / split / "images.npy", images)
        np.save(root / split / "auto_positive.npy", np.arange(len(images)) < 6)
        np.save(root / split / "walk.npy", np.repeat(np.arange(2, dtype=np.int32), 6))
    return root


def test_export_run_directory_with_dataset(run_dir, dataset, tiny_nets, tmp_path, capsys):
    out = tmp_path / "models" / "m.pt"
    assert main(["export", str(run_dir), "--out", str(out), "--calibration", str(dataset)]) == 0
    module, meta = load_exported(out, expect_size=32, expect_channels=3)
    assert meta["data_fingerprint"] == "abc123"  # from the checkpoint
    assert meta["thresholds"] == {"t_enter": 0.4, "t_exit": 0.65}
    assert meta["checkpoint"]["stage"] == "temporal" and meta["checkpoint"]["step"] == 7
    assert meta["weights_sha256"] == weights_sha256(tiny_nets)
    assert meta["calibration"]["frames"] == 12 and "(6 positives)" in meta["calibration"]["source"]
    assert meta["verification"]["frames"] == 12 and meta["verification"]["max_abs_dp"] <= 0.02
    share, (low, high) = meta["verification"]["called_traversable_fraction"], meta["verification"]["p_range"]
    printed = capsys.readouterr().out
    assert "wrote" in printed and f"the float model calls {100 * share:.0f}% of these frames traversable (p {low:.3f}" in printed
    assert sorted(p.name for p in out.parent.iterdir()) == ["m.pt"]  # no temporary files left
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask  # an ordinary file, not mkstemp's 0600


VIEW = {"fov_deg": 70.0, "pitch_deg": 20.0}


def _view_run(tiny_nets, root, view):
    """A run whose checkpoint records the view its dataset showed (as training writes it)."""
    nets = {name: (name, net) for name, net in tiny_nets.items()}
    save_checkpoint(root / "gonet-t.ckpt", stage="temporal", nets=nets, data_fingerprint="abc123", step=7, view=view)
    return root


def test_export_writes_the_view_the_checkpoint_was_trained_on(tiny_nets, tmp_path, caplog):
    """Without a dataset beside it, the model file still tells the live loop which part of the lens to cut."""
    run = _view_run(tiny_nets, tmp_path, VIEW)
    out = tmp_path / "m.pt"
    assert main(["export", str(run), "--fp32", "--out", str(out)]) == 0
    assert load_exported(out, expect_size=32, expect_channels=3)[1]["preprocessing"]["view"] == VIEW
    assert "does not record the view" not in caplog.text


def test_export_refuses_a_calibration_dataset_of_another_view(tiny_nets, dataset, tmp_path, capsys):
    run = _view_run(tiny_nets, tmp_path, VIEW)
    out = tmp_path / "m.pt"
    assert main(["export", str(run), "--fp32", "--out", str(out), "--calibration", str(dataset)]) == 2
    err = capsys.readouterr().err
    assert "the whole lens" in err and "a 70° view pitched 20° down" in err and not out.exists()


def test_export_of_an_old_checkpoint_takes_the_calibration_datasets_view_or_warns(run_dir, dataset, tmp_path, caplog):
    narrowed = tmp_path / "data"
    shutil.copytree(dataset, narrowed)
    meta = json.loads((narrowed / "dataset.json").read_text())
    (narrowed / "dataset.json").write_text(json.dumps({**meta, "view": VIEW}))
    assert main(["export", str(run_dir), "--fp32", "--out", str(tmp_path / "a.pt"), "--calibration", str(narrowed)]) == 0
    assert load_exported(tmp_path / "a.pt")[1]["preprocessing"]["view"] == VIEW
    assert main(["export", str(run_dir), "--fp32", "--out", str(tmp_path / "b.pt")]) == 0
    assert load_exported(tmp_path / "b.pt")[1]["preprocessing"]["view"] is None
    assert "does not record the view" in caplog.text


def test_export_refuses_a_disagreeing_int8_copy_and_writes_nothing(run_dir, tmp_path, capsys):
    out = tmp_path / "m.pt"
    out.write_bytes(b"the previous model")
    code = main(["export", str(run_dir / "gonet-t.ckpt"), "--out", str(out), "--max-dp", "1e-9", "--force"])
    assert code == 2
    err = capsys.readouterr().err
    assert "walkaid: error: the int8 export" in err and "nothing written" in err and "Traceback" not in err
    assert out.read_bytes() == b"the previous model"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pt"]


def test_export_refuses_a_broken_quantization(tiny_nets, tiny_frames, tmp_path):
    from walkaid.export.quantize import quantize_step_model

    def broken(model, calibration, engine, bits):
        q = quantize_step_model(model, calibration, engine, bits)
        conv = q.gen_up[-1].conv  # the generator's last layer, int8: zero its weights
        conv.set_weight_bias(torch.quantize_per_tensor(torch.zeros_like(conv.weight().dequantize()), 1.0, 0, torch.qint8), conv.bias())
        return q

    with pytest.raises(UserError, match="disagrees with the float model"):
        export_model(tiny_nets, tmp_path / "m.pt", tiny_frames, quantizer=broken)
    assert not (tmp_path / "m.pt").exists()


def test_export_never_overwrites_a_file_unasked_nor_ever_the_checkpoint_it_exports(run_dir, tmp_path, capsys):
    notes = tmp_path / "mine.pt"  # someone's file, named as a model is
    notes.write_text("mine")
    assert main(["export", str(run_dir), "--fp32", "--out", str(notes)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already exists" in err[0] and "--force" in err[0] and notes.read_text() == "mine"
    ckpt = run_dir / "gonet-t.ckpt"
    before = ckpt.read_bytes()
    for source in (run_dir, ckpt):  # the run folder or its checkpoint: --force or not, the checkpoint stays
        for force in ([], ["--force"]):
            assert main(["export", str(source), "--fp32", "--out", str(ckpt), *force]) == 2
            assert "the checkpoint being exported" in capsys.readouterr().err
    assert ckpt.read_bytes() == before
    assert main(["export", str(run_dir), "--fp32", "--out", str(tmp_path)]) == 2  # a folder is not a model file
    assert "a folder" in capsys.readouterr().err
    assert main(["export", str(run_dir), "--fp32", "--out", str(notes), "--force"]) == 0  # asked: replaced
    assert notes.read_bytes()[:2] == b"PK"  # a TorchScript archive now


def test_export_errors_are_one_line(tmp_path, capsys):
    assert main(["export", str(tmp_path), "--out", str(tmp_path / "m.pt")]) == 2
    assert "run directory without gonet-t.ckpt" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "missing.ckpt"), "--out", str(tmp_path / "m.pt")]) == 2
    assert "no such run directory or checkpoint file" in capsys.readouterr().err


def test_export_study_scores_each_recipe_and_the_noise_sensitivity(run_dir, dataset, capsys):
    assert main(["export-study", str(run_dir), "--calibration", str(dataset), "--noise", "1", "8", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    recipes = {(r["int8"], r["activation_bits"], r["bias_correction_passes"]): r for r in report["recipes"]}
    assert {(nets, 7, passes) for nets in ("InvGen, Gen, Dis", "InvGen, Gen") for passes in (0, 2)} <= set(recipes)
    assert all(r["frames"] == 12 for r in recipes.values())
    assert all(0 < r["max_abs_dp"] < 0.5 for r in recipes.values())  # int8 differs from float, but not wildly
    one, eight = report["noise"]
    assert one["noise_grey_levels"] == 1 and eight["noise_grey_levels"] == 8
    assert 0 < one["mean_abs_dp"] < eight["mean_abs_dp"]  # more noise moves p more
    # the help promises 8-bit rows where the CPU runs them; where it cannot, the report says why (found by a helper)
    if all(r["activation_bits"] == 7 for r in report["recipes"]):
        assert report["note"].startswith("No 8-bit rows: this CPU's int8 engine cannot run full-range activations")
    else:
        assert report["note"] is None and any(r["activation_bits"] == 8 for r in report["recipes"])


def test_export_study_refuses_bad_noise_levels(run_dir, dataset, capsys):
    assert main(["export-study", str(run_dir), "--calibration", str(dataset), "--noise", "0"]) == 2
    assert "--noise levels must be in (0, 64] grey levels, got 0" in capsys.readouterr().err


@pytest.mark.parametrize("flags, message", [
    (["--seed", "1"], "--seed: only with --untrained"),  # the checkpoint's own network: it was ignored
    (["--max-dp", "2"], "--max-dp must be between 0 and 1"),
    (["--max-dp", "-1"], "--max-dp must be between 0 and 1"),
    (["--max-flips", "5"], "--max-flips must be between 0 and 1"),
    (["--out", "FILE/m.pt"], "a-file: is a file, not a folder"),  # before quantizing, not after
    (["--out", "FILE.yaml"], "a model file is named NAME.pt"),
    (["--engine", "foo"], "quantized engine 'foo' is not supported"),
])
def test_export_checks_its_limits_and_out_before_any_work(run_dir, tmp_path, capsys, monkeypatch, flags, message):
    def no_work(*args, **kwargs):
        raise AssertionError("the checkpoint was loaded before the flags were checked")

    monkeypatch.setattr("walkaid.export.script.export_checkpoint", no_work)
    (tmp_path / "a-file").write_text("kept")
    flags = [str(tmp_path / "a-file" / "m.pt") if f == "FILE/m.pt" else str(tmp_path / "m.yaml") if f == "FILE.yaml"
             else f for f in flags]
    argv = ["export", str(run_dir / "gonet-t.ckpt"), "--out", str(tmp_path / "m.pt"), *flags]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not (tmp_path / "m.pt").exists()


def test_export_study_needs_noise_levels_and_the_models_own_view(tiny_nets, dataset, tmp_path, capsys):
    ckpt = _view_run(tiny_nets, tmp_path, VIEW) / "gonet-t.ckpt"  # trained on a view; the dataset shows the whole lens
    assert main(["export-study", str(ckpt), "--calibration", str(dataset), "--noise"]) == 2
    assert "--noise needs one or more levels" in capsys.readouterr().err
    assert main(["export-study", str(ckpt), "--calibration", str(dataset), "--noise", "2"]) == 2
    assert "but the model was trained on" in capsys.readouterr().err



def test_export_refuses_a_calibration_dataset_smaller_than_the_model(run_dir, dataset, tmp_path, capsys):
    import shutil

    small = tmp_path / "small"
    shutil.copytree(dataset, small)
    meta = json.loads((small / "dataset.json").read_text())
    (small / "dataset.json").write_text(json.dumps({**meta, "image_size": 16}))
    assert main(["export", str(run_dir), "--fp32", "--out", str(tmp_path / "m.pt"), "--calibration", str(small)]) == 2
    assert "16 px frames, smaller than the model's 32 px" in capsys.readouterr().err and not (tmp_path / "m.pt").exists()


def test_the_untrained_models_options_are_refused_for_a_checkpoint(run_dir, tmp_path, capsys):
    """--width 99 --seed 5 with a checkpoint wrote the checkpoint's own network, the options ignored."""
    assert main(["export", str(run_dir), "--fp32", "--out", str(tmp_path / "m.pt"), "--width", "99", "--seed", "5"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "walkaid: error: --width, --seed: only with --untrained (a checkpoint exports at its own size, width and channels)"]
    assert not (tmp_path / "m.pt").exists()


def test_verify_frames_counts_without_a_calibration_dataset_too(run_dir, tmp_path):
    """Without --calibration the generator's frames verify the export: 64 of them, whatever --verify-frames said."""
    out = tmp_path / "m.pt"
    assert main(["export", str(run_dir), "--fp32", "--out", str(out), "--verify-frames", "5"]) == 0
    assert read_metadata(out)["verification"]["frames"] == 5
    assert main(["export", "--untrained", "--fp32", "--out", str(tmp_path / "u.pt"), "--verify-frames", "7"]) == 0
    assert read_metadata(tmp_path / "u.pt")["verification"]["frames"] == 7


def test_an_untrained_model_takes_its_own_options(tmp_path, capsys):
    out = tmp_path / "u.pt"
    assert main(["export", "--untrained", "--fp32", "--size", "32", "--width", "4", "--seed", "1", "--out", str(out)]) == 0
    meta = read_metadata(out)
    assert meta["untrained"] is True and meta["image_size"] == 32
    assert main(["export", "--untrained", "--fp32", "--seed", "-1", "--out", str(tmp_path / "v.pt")]) == 2
    assert "--seed must be 0 or more, got -1" in capsys.readouterr().err



def test_agreement_on_frames_all_called_one_way_is_said_to_mean_little():
    """Found by a helper: a tiny model whose p sat at 0.61-0.64 on every frame passed with 0 flips, and nothing said why."""
    from walkaid.export.commands import one_way_note

    assert one_way_note({"called_traversable_fraction": 1.0, "p_range": [0.609, 0.635]}) == (
        "the float model calls 100% of these frames traversable (p 0.609 to 0.635); all one way, so the agreement says little")
    assert one_way_note({"called_traversable_fraction": 0.4, "p_range": [0.1, 0.9]}).endswith("(p 0.100 to 0.900)")
    assert one_way_note({}) == "the float model's own calls on these frames were not recorded"  # files exported before


def test_export_refuses_a_disk_too_full_before_writing(tiny_nets, tiny_frames, tmp_path, monkeypatch):
    """torch.jit.save on a full disk ends the process (a C++ terminate), leaving a hidden .check file: so the
    space the two files need is measured first, and too little is one line with nothing written."""
    import shutil

    from walkaid.export.script import SAVE_MARGIN_BYTES

    usage = shutil.disk_usage(tmp_path)
    weights = sum(t.numel() * t.element_size() for net in tiny_nets.values() for t in net.state_dict().values())
    needed = 2 * weights + SAVE_MARGIN_BYTES
    monkeypatch.setattr("walkaid.outdir.shutil.disk_usage", lambda path: usage._replace(free=needed - 1))
    with pytest.raises(UserError, match=rf"^{tmp_path}: \d+\.\d MB free on its disk, exporting m\.pt needs about "):
        export_model(tiny_nets, tmp_path / "m.pt", tiny_frames, precision="fp32")
    with pytest.raises(UserError, match="nothing was written"):  # a folder to make is not made either (a review)
        export_model(tiny_nets, tmp_path / "new" / "m.pt", tiny_frames, precision="fp32")
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr("walkaid.outdir.shutil.disk_usage", lambda path: usage._replace(free=needed))
    export_model(tiny_nets, tmp_path / "m.pt", tiny_frames, precision="fp32")
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]


def test_a_combined_checkpoint_is_exported_with_each_stages_steps(tiny_nets, dataset, tmp_path):
    """Found in earlier notes: a model file from `walkaid train all` said step 0, the combined file's made-up step."""
    nets = {name: (name, net) for name, net in tiny_nets.items()}
    steps = {"gan": 1452, "invgen": 600, "temporal": 90}
    save_checkpoint(tmp_path / "gonet-t.ckpt", stage="gonet-t", nets=nets, data_fingerprint="abc123", stage_steps=steps)
    out = tmp_path / "m.pt"
    assert main(["export", str(tmp_path / "gonet-t.ckpt"), "--fp32", "--out", str(out), "--calibration", str(dataset)]) == 0
    _, meta = load_exported(out, expect_size=32, expect_channels=3)
    assert meta["checkpoint"]["stage"] == "gonet-t" and meta["checkpoint"]["stage_steps"] == steps
    assert "step" not in meta["checkpoint"]


def test_export_says_what_it_wrote_once(run_dir, tmp_path, capsys, caplog):
    """Found by a developer walk-through: "wrote models/X.pt" came twice, as a log line and as the printed line."""
    caplog.set_level("INFO")
    out = tmp_path / "m.pt"
    assert main(["export", str(run_dir), "--fp32", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    said = captured.out + captured.err + caplog.text
    assert said.count(f"wrote {out}") == 1 and f"wrote {out}: fp32 GONet+T 32 px" in captured.out


def test_a_run_stopped_before_gonet_t_and_its_stage_checkpoint_say_how_to_get_a_model(tiny_nets, run_dir, tmp_path, capsys):
    """Found by a developer walk-through: export of a run stopped in its GAN stage said only "run directory without
    gonet-t.ckpt"; `model info` on its gan.ckpt advised `walkaid export`, which refuses that checkpoint."""
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "run.json").write_text("{}")
    (run / "config.yaml").write_text("preset: tiny\n")
    gan = save_checkpoint(run / "checkpoints" / "gan.ckpt", stage="gan",
                          nets={name: (name, tiny_nets[name]) for name in ("gen", "dis")})
    out = tmp_path / "m.pt"
    assert main(["export", str(run), "--fp32", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"finish the run with `walkaid train all --resume {run}`, then export it" in err, err
    assert main(["model", "info", str(gan)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{gan}: a training checkpoint, not an exported model file" in err, err
    assert "make one from it with `walkaid export`" not in err
    assert (f"(of the gan stage; `walkaid export` takes the gonet-t.ckpt that `walkaid train all` writes last: "
            f"finish the run with `walkaid train all --resume {run}`, then `walkaid export {run}`)") in err
    assert main(["model", "info", str(run_dir / "gonet-t.ckpt")]) == 2  # what export takes is still named so
    assert "a training checkpoint, not an exported model file (make one from it with `walkaid export`)" in capsys.readouterr().err
    assert not out.exists()
    # once the run is finished, its stage checkpoints point at exporting it, not at resuming it (found by a review)
    save_checkpoint(run / "gonet-t.ckpt", stage="gonet-t", nets={name: (name, tiny_nets[name]) for name in ("gen", "dis")})
    assert main(["model", "info", str(gan)]) == 2
    assert f"(of the gan stage; the run is finished: `walkaid export {run}` exports its gonet-t.ckpt)" in capsys.readouterr().err
    assert main(["export", str(gan), "--fp32", "--out", str(out)]) == 2  # a stage checkpoint given to export says the same
    assert f"it has dis, gen) (of the gan stage; the run is finished: `walkaid export {run}`" in capsys.readouterr().err
