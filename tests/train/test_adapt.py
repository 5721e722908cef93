"""walkaid adapt: a tiny walk adapts end to end; exclusions, refusals and resume."""

import json
import math
import re
import shutil

import numpy as np
import pytest
import torch

from walkaid.cli import main
from walkaid.config import WalkaidConfig
from walkaid.data.walk import CameraModel, WalkMeta
from walkaid.data.walk_writer import WalkWriter
from walkaid.train import adapt


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """An untrained 32 px GONet+T saved as a training checkpoint (adapt fine-tunes checkpoints)."""
    from walkaid.checkpoint import save_checkpoint
    from walkaid.export.untrained import untrained_nets

    nets = untrained_nets(image_size=32, width=8, seed=0)
    path = tmp_path_factory.mktemp("model") / "gonet-t.ckpt"
    save_checkpoint(path, stage="gonet-t", nets={k: (k, v) for k, v in nets.items()}, step=0, epoch=0, complete=True,
                    invgen_lambda=0.1)
    return path


def write_walk(path, frames: int, speed_mps: float = 1.0, layout: str = "mono"):
    rng = np.random.default_rng(0)
    width = 64 if layout == "stereo-sbs" else 32
    meta = WalkMeta(fps=3.0, width_px=width, height_px=32, camera=CameraModel(), source="test", building="home", layout=layout)
    with WalkWriter(path, meta, video="png") as writer:
        for i in range(frames):
            writer.add(rng.integers(0, 255, (32, width, 3), dtype=np.uint8), t_s=i / 3, speed_mps=speed_mps, yaw_rate_rps=0.0)
    return path


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    return write_walk(tmp_path_factory.mktemp("walk") / "walk", 180)  # one minute


def test_a_tiny_walk_adapts_end_to_end_and_records_what_it_learnt_from(tmp_path, tiny_checkpoint, walk, capsys):
    from walkaid.modelfile import read_metadata
    from walkaid.runtime.model import load_model

    out = tmp_path / "home.fp32.pt"
    args = ["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "3", "--no-progress"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "false alarms per 10 min" in printed and "clear walking UNSAFE" in printed and "wrote" in printed
    assert "always UNSAFE" in printed and "never UNSAFE 0.00 and 0.0%" in printed
    counts = re.search(r"Of the 180 frames, (\d+) were learnt from, (\d+) before the held-out part left out and the last "
                       r"(\d+) held out", printed)
    assert counts and sum(int(n) for n in counts.groups()) == 180  # found by a review: the line did not add up
    assert set(read_metadata(out)["adapted"]["held_out_references"]) == {"always_unsafe", "never_unsafe", "caregiver"}
    adapted = read_metadata(out)["adapted"]
    assert adapted["walks"] == [str(walk)] and adapted["fine_tune"]["steps"] == 3
    from walkaid.train.adapt_commands import noisier_than_before

    after = next(r for r in adapted["offset_sweep"] if r["logit_offset"] == adapted["logit_offset"])
    worse = noisier_than_before(adapted["held_out_false_alarms_before"], after)
    assert ("WARNING: on the held-out part the adapted model is noisier" in printed) == bool(worse)
    assert adapted["settings"]["lam"] == adapted["invgen_lambda"] is not None  # the lambda it was fine-tuned with
    certified = adapted["frames"] - adapted["excluded_frames"]
    assert adapted["frames"] == 180 and adapted["train_frames"] == round(0.75 * certified)
    # the held-out part is every frame after the cut, certified or not, as the LSTM meets it live
    assert certified - adapted["train_frames"] <= adapted["held_out_frames"] <= 180 - adapted["train_frames"]
    model = load_model(out)
    p = model.step(torch.zeros(1, 3, 32, 32), model.initial_state())[0]
    assert np.isfinite(p) and 0.0 <= p <= 1.0  # a probability
    assert (tmp_path / "home.ckpt").is_file()  # so it can be adapted again or exported as int8
    from walkaid.checkpoint import load_checkpoint

    beside = load_checkpoint(tmp_path / "home.ckpt")  # says what adapted it, not as if it were training
    assert beside["adapt_steps"] == 3 and "step" not in beside and read_metadata(out)["checkpoint"]["adapt_steps"] == 3
    assert beside.get("stage_steps") == load_checkpoint(tiny_checkpoint).get("stage_steps")
    assert not list(tmp_path.glob(".home*.adapt-*"))  # the work file is gone
    assert main(args) == 2  # never overwrites
    assert "already exists" in capsys.readouterr().err


def test_excluded_ranges_are_left_out(tmp_path, tiny_checkpoint, walk):
    from walkaid.modelfile import read_metadata

    def adapted(*extra):
        out = tmp_path / f"m{len(extra)}.fp32.pt"
        assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "1",
                     "--no-progress", *extra]) == 0
        return read_metadata(out)["adapted"]

    plain = adapted()
    cut = adapted("--exclude", "10-20", "--exclude", "30-31")
    # 31 frames lie in [10, 20] s and 4 in [30, 31] s at 3 Hz, all certified by the speed rule mid-walk
    assert cut["excluded_frames"] == plain["excluded_frames"] + 35
    assert cut["train_frames"] == round(0.75 * (180 - cut["excluded_frames"]))
    assert cut["exclude_s"] == [[10.0, 20.0], [30.0, 31.0]]
    # the excluded frames (all before the cut) are the calibration's other class; without them it is skipped
    assert "skipped" in plain["output_calibration"] and plain["output_calibration"]["excluded_frames"] == 0
    assert cut["output_calibration"]["excluded_frames"] == 35
    assert cut["output_calibration"]["clear_frames"] + 35 == 180 - cut["held_out_frames"]
    # with two walks, one --exclude list marks both of them: not the hazards of either, so no calibration
    two, again = tmp_path / "two.fp32.pt", tmp_path / "again"
    shutil.copytree(walk, again)
    assert main(["adapt", str(walk), str(again), "--model", str(tiny_checkpoint), "--out", str(two), "--steps", "1",
                 "--no-progress", "--exclude", "10-20"]) == 0
    both = read_metadata(two)["adapted"]
    assert both["walks"] == [str(walk), str(again)] and both["excluded_by_caregiver_frames"] == 62
    assert "several walks and --exclude" in both["output_calibration"]["skipped"]
    assert "several walks and --exclude" in both["warnings_against_original"]["skipped"]  # nor a comparison (a review)


def test_several_walks_each_with_its_hazards_csv_are_calibrated_and_checked_walk_by_walk(tmp_path, tiny_checkpoint, walk,
                                                                                         capsys):
    """Found by a README walk-through: two walks, each with its hazards.csv and no --exclude, skipped the
    calibration, the cap that keeps the caregiver's warnings and the comparison with the model it started
    from, "because --exclude applies to each", though none was given."""
    from walkaid.modelfile import read_metadata

    monday, tuesday = tmp_path / "monday", tmp_path / "tuesday"
    for folder, span in ((monday, "10,15,bin"), (tuesday, "30,36,box")):
        shutil.copytree(walk, folder)
        (folder / "hazards.csv").write_text(f"start_s,end_s,what\n{span}\n")

    def adapted(*walks):
        out = tmp_path / f"{'-'.join(w.name for w in walks)}.fp32.pt"
        assert main(["adapt", *map(str, walks), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "1",
                     "--no-progress"]) == 0
        return read_metadata(out)["adapted"]

    alone = [adapted(monday), adapted(tuesday)]
    capsys.readouterr()
    both = adapted(monday, tuesday)
    printed = capsys.readouterr().out
    assert "several walks" not in both["output_calibration"].get("skipped", "")  # an untrained model may rank too badly
    assert "skipped" not in both["caregiver_warnings"]
    assert both["output_calibration"]["excluded_frames"] == sum(a["output_calibration"]["excluded_frames"] for a in alone)
    against = both["warnings_against_original"]
    assert "skipped" not in against and against["stretches"] == sum(a["warnings_against_original"]["stretches"] for a in alone)
    assert "on the walks' " in printed and "not compared" not in printed


def test_a_stretch_lost_on_one_of_several_walks_names_that_walk():
    from walkaid.runtime.hysteresis import HysteresisSettings
    from walkaid.train.adapt_commands import warnings_lines

    loop = adapt.RecordedLoop(WalkaidConfig(), HysteresisSettings(0.45, 0.6, 0.6, 1.0))
    t = np.arange(0, 40, 1 / 3)
    hazard = (t >= 20) & (t < 28)
    original = np.where(hazard, 0.1, 0.9)
    w = adapt.warnings_against([original, original], [original, np.full_like(t, 0.9)], [t, t], loop, [~hazard, ~hazard],
                               walks=["monday", "tuesday"])
    assert (w["stretches"], w["warned_before"], w["warned_after"]) == (2, 2, 1)
    assert w["lost"] == [{"walk": "tuesday", "stretch_s": [20.0, pytest.approx(27.667, abs=1e-3)], "warned_at_s": w["lost"][0]["warned_at_s"]}]
    assert warnings_lines(w, "walks'")[1].startswith("WARNING: the adapted model no longer warns of the range 20.0-27.7 s of tuesday")


def test_the_parts_of_each_walk_are_joined_again_in_walk_order():
    positives = adapt.Positives(torch.zeros(0), [], [], [], 0, 0, [], [], [], holdout_walk=[0, 2], before_cut_walk=[0, 1, 2])
    joined = positives.whole_walks([np.array([1, 2]), np.array([5]), np.array([7])], [np.array([3]), np.array([8, 9])], 3)
    assert [list(x) for x in joined] == [[1, 2, 3], [5], [7, 8, 9]]


def test_frames_the_live_loop_would_not_read_are_gaps_in_the_held_out_and_calibration_parts():
    """Found by a review: black frames were left out of the fine-tuning but scored in the held-out part as
    clear walking (and calibrated as clear), with a p the live loop never computes for them."""
    n = 120
    images = [np.arange(n, dtype=np.uint8)[:, None, None, None].repeat(3, 1).repeat(4, 2).repeat(4, 3)]
    t = [np.arange(n) / 3.0]
    judged = np.ones(n, bool)
    judged[[10, 11, 100, 101, 102]] = False  # a covered lens before the cut and after it
    keep = [judged.copy()]
    settings = adapt.AdaptSettings(min_positives=10)
    positives = adapt.split_positives(images, t, keep, settings, ["walk"], unjudged=5, judged=[judged])
    seen = np.concatenate([s[:, 0, 0, 0].numpy() for s in positives.before_cut + positives.holdout])
    assert list(seen) == [i for i in range(n) if judged[i]]  # every frame the loop reads, once, in walk order
    assert np.concatenate(positives.holdout_t_s + positives.before_cut_t_s).size == n - 5
    assert positives.frames == n and all(c.all() for c in positives.holdout_clear + positives.before_cut_clear)


@pytest.mark.parametrize("extra, message", [
    (["--exclude", "0-50"], "151 of 180 frames are excluded (more than 50%: 151 by --exclude): record a walk"),
    (["--exclude", "5-3"], "--exclude must be START-END"),
    (["--exclude", "1e1-2e1"], "--exclude must be START-END"),  # plain decimals, as a hazards.csv takes them
    (["--exclude", "1_0-12"], "--exclude must be START-END"),
    (["--steps", "0"], "--steps must be at least 1"),
    (["--calibration-frames", "-1"], "--calibration-frames must be at least 1"),  # a traceback until a review
    (["--seed", "-1"], "--seed must be 0 or more"),
    (["--max-false-alarms", "-1"], "--max-false-alarms must be a number of 0 or more per 10 minutes, got -1"),
    # typed in minutes, say: the obstacle's frames would be learnt from as clear walking
    (["--exclude", "10-20", "--exclude", "500-600"], "--exclude 500-600: no frame falls in it"),
])
def test_refusals_are_one_line(tmp_path, tiny_checkpoint, walk, capsys, extra, message):
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "m.pt"), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "m.pt").exists()


@pytest.mark.parametrize("named_as_before", [False, True])  # True: the work file's name until session 34
def test_a_refused_int8_export_keeps_the_fine_tuning_for_the_float_file(tmp_path, tiny_checkpoint, walk, capsys, monkeypatch,
                                                                        named_as_before):
    """Found by an audit: --int8 refused by its verification after the whole fine-tuning left a 26 MB hidden
    file no rerun could use, without a word; the shipped model has no int8 copy, so this is the usual case."""
    import walkaid.export.script as script
    from walkaid.errors import UserError

    export = script.export_model

    def refuse_int8(nets, out, frames, precision, meta):
        if precision == "int8":
            raise UserError(f"{out}: int8 differs from fp32 by max |dp| 0.9 (allowed 0.05): nothing written")
        return export(nets, out, frames, precision=precision, meta=meta)

    monkeypatch.setattr(script, "export_model", refuse_int8)
    base = ["adapt", str(walk), "--model", str(tiny_checkpoint), "--steps", "3", "--no-progress"]
    assert main(base + ["--out", str(tmp_path / "home.int8.pt"), "--int8"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"the same command with --out {tmp_path / 'home.fp32.pt'} and without --int8" in err[0]
    (kept,) = tmp_path.glob(".home.ckpt.adapt-*")
    assert not (tmp_path / "home.int8.pt").exists()
    if named_as_before:  # an interrupted run of an earlier version: resumed too
        kept.rename(tmp_path / kept.name.replace(".home.ckpt.", ".home.fp32.pt."))
    import walkaid.train.augment as augment_module

    def no_training_step(*args, **kwargs):
        raise AssertionError("fine-tuned again instead of reusing the kept fine-tuning")

    monkeypatch.setattr(augment_module, "augment", no_training_step)  # fine_tune's every step augments first
    assert main(base + ["--out", str(tmp_path / "home.fp32.pt")]) == 0
    assert (tmp_path / "home.fp32.pt").is_file() and not list(tmp_path.glob(".home*.adapt-*"))


def test_a_walk_given_twice_is_refused(tmp_path, tiny_checkpoint, walk, capsys):
    """It was adapted on twice, its held-out frames counted twice (as tune and dataset build refuse it)."""
    assert main(["adapt", str(walk), f"{walk}/", "--model", str(tiny_checkpoint), "--out", str(tmp_path / "m.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"walkaid: error: adapt: {walk}/ is listed twice (as {walk}); its frames would count twice"]
    assert not (tmp_path / "m.pt").exists()


def test_a_model_that_is_not_a_model_is_named_so(tmp_path, walk, capsys):
    (tmp_path / "notes.txt").write_text("hello")
    assert main(["adapt", str(walk), "--model", str(tmp_path / "notes.txt"), "--out", str(tmp_path / "m.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "notes.txt: not a model" in err[0] and not (tmp_path / "m.pt").exists()


def test_an_existing_checkpoint_beside_out_is_never_overwritten(tmp_path, tiny_checkpoint, walk, capsys):
    """--out NAME.pt writes NAME.ckpt beside it: naming it after the source would overwrite the source."""
    source = tmp_path / "gonet-t.ckpt"
    source.write_bytes(tiny_checkpoint.read_bytes())
    assert main(["adapt", str(walk), "--model", str(source), "--out", str(tmp_path / "gonet-t.pt"), "--steps", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"its checkpoint {source} already exists" in err and len(err.splitlines()) == 1
    assert source.read_bytes() == tiny_checkpoint.read_bytes() and not (tmp_path / "gonet-t.pt").exists()


def test_an_out_that_cannot_be_written_is_refused_before_any_work(tmp_path, tiny_checkpoint, walk, capsys):
    (tmp_path / "a-file").write_text("not a folder")
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "a-file" / "m.pt")]) == 2
    err = capsys.readouterr().err.strip()
    assert "is a file" in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "home.yaml")]) == 2
    assert "a model file is named NAME.pt" in capsys.readouterr().err and not (tmp_path / "home.yaml").exists()


def test_a_walk_too_short_or_of_another_lens_is_refused(tmp_path, tiny_checkpoint, capsys):
    short = write_walk(tmp_path / "short", 40)
    assert main(["adapt", str(short), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "m.pt")]) == 2
    err = capsys.readouterr().err
    assert "adaptation needs at least" in err and "record a longer walk" in err and len(err.splitlines()) == 1
    stereo = write_walk(tmp_path / "stereo", 180, layout="stereo-sbs")  # a dual fisheye, recorded as walkaid run records it
    assert main(["adapt", str(stereo), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "m.pt")]) == 2
    assert "a stereo-sbs walk (a dual fisheye's two lenses side by side) and the model reads one lens: say which in " \
           "--config, fisheye.lens: dual-left or dual-right" in capsys.readouterr().err
    (tmp_path / "dual.yaml").write_text("fisheye:\n  lens: dual-left\n")  # as the live loop reads it (found by a walk-through)
    assert main(["adapt", str(stereo), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "m.pt"), "--steps", "1",
                 "--config", str(tmp_path / "dual.yaml"), "--no-progress"]) == 0


def test_a_walk_that_is_no_view_of_the_configured_fisheye_is_warned_of(tmp_path, tiny_checkpoint, caplog, capsys):
    """adapt learns "clear floor" from what the model reads of the walk: a rectilinear camera's frames (lit to their
    corners) or a circle set for far larger frames (read as black) teach it another camera."""
    short = write_walk(tmp_path / "short", 40)  # refused as too short after its frames were read: no fine-tuning
    assert main(["adapt", str(short), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "m.pt")]) == 2
    assert "of the frame outside the fisheye circle is lit" in caplog.text
    caplog.clear()
    (tmp_path / "wide.yaml").write_text("fisheye:\n  radius_px: 100\n")
    assert main(["adapt", str(short), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "m.pt"),
                 "--config", str(tmp_path / "wide.yaml")]) == 2
    assert "of the fisheye view the model reads lies outside the frame (fisheye.radius_px 100)" in caplog.text


def test_an_exported_file_without_its_checkpoint_is_refused(tmp_path, tiny_model, walk, capsys):
    assert main(["adapt", str(walk), "--model", str(tiny_model), "--out", str(tmp_path / "m.pt")]) == 2
    err = capsys.readouterr().err
    assert "an exported file cannot be fine-tuned and its checkpoint" in err and "is missing" in err


def test_a_resumed_fine_tune_equals_an_uninterrupted_one(tmp_path):
    from walkaid.export.untrained import untrained_nets

    nets = untrained_nets(image_size=32, width=8, seed=0)
    images = torch.from_numpy(np.random.default_rng(1).integers(0, 255, (40, 3, 32, 32), dtype=np.uint8))
    whole, _ = adapt.fine_tune(nets, images, adapt.AdaptSettings(steps=6, batch_size=8, lam=0.1), progress=False)
    work = tmp_path / "work.pt"
    adapt.fine_tune(nets, images, adapt.AdaptSettings(steps=3, batch_size=8, lam=0.1), checkpoint=work, progress=False)
    resumed, info = adapt.fine_tune(nets, images, adapt.AdaptSettings(steps=6, batch_size=8, lam=0.1), checkpoint=work, progress=False)
    assert info["steps"] == 6
    with pytest.raises(ValueError, match="more than the 3 asked for"):  # a work file further on is not silently used
        adapt.fine_tune(nets, images, adapt.AdaptSettings(steps=3, batch_size=8, lam=0.1), checkpoint=work, progress=False)
    for name in ("gen", "invgen"):
        for a, b in zip(whole[name].state_dict().values(), resumed[name].state_dict().values()):
            assert torch.equal(a, b)
    # and it learnt: the reconstruction of these frames improved
    for key in ("gen", "invgen"):
        assert any(not torch.equal(a, b) for a, b in zip(nets[key].state_dict().values(), whole[key].state_dict().values()))


def test_the_offset_is_the_smallest_that_meets_the_false_alarm_target():
    from walkaid.runtime.hysteresis import HysteresisSettings

    standard = HysteresisSettings(0.45, 0.6, 0.6, 1.0)
    loop = adapt.RecordedLoop(WalkaidConfig(), standard)
    t = np.arange(0, 120, 1 / 3)
    p = np.where((t % 20) < 3, 0.3, 0.7)  # an alarm every 20 s on clear walking: 30 per 10 min
    offset, rows = adapt.choose_offset([p], [t], loop, None, 1.0)
    assert next(r for r in rows if r["logit_offset"] == 0)["false_alarms"] == 6 and offset > 0
    assert adapt.shift_p(np.array([0.3]), offset)[0] > 0.45  # the dips no longer cross t_enter
    assert rows[-1]["per_10min"] <= 1.0 and all(r["per_10min"] > 1.0 for r in rows[:-1])
    # a model already quiet there is left as it is (never made more sensitive than trained)
    quiet, rows = adapt.choose_offset([np.full(len(t), 0.999)], [t], loop, None, 1.0)
    assert quiet == 0.0 and len(rows) == 1 and rows[0]["false_alarms"] == 0
    # an alarm that begins at a hazard and never ends is a false alarm once clear walking begins, as the
    # benchmark counts it (it counted none when only onsets counted), and its clear time UNSAFE has a target too
    hazard_then_stuck = np.where(t < 10, 0.3, 0.55)  # below t_enter at the hazard, then never above t_exit
    clear_after = t >= 10
    row = adapt.held_out_false_alarms([hazard_then_stuck], [t], loop, [clear_after], 0.0)
    assert row["false_alarms"] == 1 and row["clear_unsafe_fraction"] == 1.0
    stuck_offset, _ = adapt.choose_offset([hazard_then_stuck], [t], loop, [clear_after], 1.0, 0.05)
    assert stuck_offset > 0 and adapt.shift_p(np.array([0.55]), stuck_offset)[0] > 0.6
    assert adapt.choose_offset([hazard_then_stuck], [t], loop, [clear_after], 1.0)[0] > 0.0
    # an alarm that starts inside an excluded stretch and ends within CLEAR_GRACE_S of it is not false:
    # the caregiver said something was there
    clear = (t % 20) >= 3
    assert adapt.alarms(p, t, loop, clear)[0] == 0 and adapt.alarms(p, t, loop)[0] == 6
    lingering = np.where((t % 20) < 6, 0.3, 0.7)  # still low 3 s after each excluded stretch: past the grace
    assert adapt.alarms(lingering, t, loop, clear)[0] == 6
    assert adapt.alarms(p, t, loop, clear)[2] == pytest.approx(np.sum(adapt.scored_clear(t, clear)) / 3)
    head = torch.nn.Module()
    head.out = torch.nn.Linear(2, 1)
    shifted = adapt.rescale_output(head, offset=offset)
    assert torch.isclose(shifted.out.bias, head.out.bias + offset).all()
    assert torch.equal(shifted.out.weight, head.out.weight)


def test_the_held_out_figures_come_with_both_floors_under_the_same_count():
    """The printed held-out figures had no floors: always UNSAFE scores few false alarms under the onset
    count, and only its clear time UNSAFE shows it up."""
    from walkaid.runtime.hysteresis import HysteresisSettings

    standard = HysteresisSettings(0.45, 0.6, 0.6, 1.0)
    loop = adapt.RecordedLoop(WalkaidConfig(), standard)
    t = np.arange(0, 60, 1 / 3)
    clear = t >= 5  # the first 5 s excluded by the caregiver
    refs = adapt.held_out_references([t], loop, [clear])
    always, never = refs["always_unsafe"], refs["never_unsafe"]
    assert always["clear_unsafe_fraction"] == 1.0 and always["false_alarms"] == 1  # however it began: not 0
    assert never["clear_unsafe_fraction"] == 0.0 and never["false_alarms"] == 0
    assert adapt.held_out_references([t], loop, None)["always_unsafe"]["false_alarms"] == 1
    # the ceiling computed, not written in (found by an audit): UNSAFE in the excluded stretch, clear after it, no alarm
    word = refs["caregiver"]
    assert word["false_alarms"] == 0 and word["clear_unsafe_fraction"] == 0.0
    # and it warns of what the caregiver excluded, which never UNSAFE (as quiet) does not
    hazard = clear & ~((t >= 30) & (t < 36))  # and 30-36 s: a stretch inside the walk
    refs = adapt.held_out_references([t], loop, [hazard])
    assert [(refs[k]["excluded_stretches"], refs[k]["excluded_stretches_warned"]) for k in ("caregiver", "never_unsafe",
                                                                                           "always_unsafe")] == [(2, 2), (2, 0), (2, 2)]
    assert refs["caregiver"]["false_alarms"] == refs["never_unsafe"]["false_alarms"] == 0


def test_the_held_out_part_is_counted_through_the_live_loop_as_the_benchmark_counts_it():
    """Found in review: adapt counted its held-out false alarms, and the floors beside them, with a bare
    hysteresis over the frames, while tune, replay and evaluate warnings run recorded p through the live
    loop. A camera gap (the loop calls the camera lost and forgets its alarm, which starts again when the
    frames return) and a model error (the loop holds a pending warning; a bare NaN restarted its dwell)
    counted otherwise than the benchmark would count them on the same frames."""
    from walkaid.data.walk import TRUTH_DTYPE
    from walkaid.replay.metrics import evaluate, false_alarm_starts
    from walkaid.replay.recorded import Trace, recorded_parts, reference_rows, simulate_ticks
    from walkaid.runtime.hysteresis import Hysteresis, HysteresisSettings

    config = WalkaidConfig()
    standard = HysteresisSettings(0.45, 0.6, 0.6, 1.0)
    t = np.arange(0, 120, 1 / 3)
    t = t[(t < 40) | (t >= 43)]  # the camera gave nothing for 3 s (lost after camera.lost_after_s, 1 s)
    p = np.full(len(t), 0.8)
    p[(t >= 30) & (t < 55)] = 0.3  # one long alarm, across the gap
    dip = int(np.flatnonzero(t >= 80)[0])
    p[dip : dip + 4] = [0.3, 0.3, np.nan, 0.3]  # a model error inside a dip of 1 s, over dwell_enter_s
    bare = Hysteresis(standard)
    unsafe = np.array([bare.update(float(a), float(b)) == "UNSAFE" for a, b in zip(p, t)])
    assert false_alarm_starts(unsafe, t >= 2).sum() == 1  # what adapt counted: one alarm, no gap, no dip

    # the benchmark's count on these frames: the live loop over the recorded p, scored by evaluate
    # (a truth with nothing in the way: clear walking from 2 s on, where adapt's ticks are clear too)
    truth = np.zeros(len(t), TRUTH_DTYPE)
    truth["frame"], truth["t_s"], truth["traversable"] = np.arange(len(t)), t, 1
    truth["hazard_distance_m"] = truth["hazard_bearing_deg"] = truth["corridor_distance_m"] = np.nan
    trace = Trace("held out", np.arange(len(t)), t, p, truth, float(t[0]))
    parts = recorded_parts(config)
    ticks = simulate_ticks(trace, config, standard, parts)
    benchmark = evaluate(truth=truth, **ticks)
    assert benchmark["false_alarms"] == 3  # the alarm before the gap, again after it, and the dip

    loop = adapt.RecordedLoop(config, standard)
    assert adapt.held_out_false_alarms([p], [t], loop, None, 0.0)["false_alarms"] == benchmark["false_alarms"]
    assert adapt.alarms(p, t, loop)[0] == benchmark["false_alarms"]
    # a tick in the gap takes the caregiver's word of the frame before it: inside an excluded stretch, not clear
    gap = (ticks["t_s"] > 40) & (ticks["t_s"] < 43)
    excluded = (t >= 38) & (t < 45)
    assert gap.sum() == 8 and not adapt.scored_clear(t, ~excluded, ticks["t_s"])[gap].any()
    # the floors too: always UNSAFE forgets its alarm in the gap as the model's loop does (the bare count: 1)
    floors = reference_rows(trace, config, standard, parts)
    refs = adapt.held_out_references([t], loop, None)
    assert refs["always_unsafe"]["false_alarms"] == floors["always_unsafe"]["false_alarms"] == 2
    assert refs["never_unsafe"]["false_alarms"] == floors["never_unsafe"]["false_alarms"] == 0
    # and the offset search sees it: the dip's alarm (and the gap's second one) go only once p clears t_enter
    offset, rows = adapt.choose_offset([p], [t], loop, None, 0.0)
    assert rows[0]["false_alarms"] == 3 and adapt.shift_p(np.array([0.3]), offset)[0] >= 0.45

def test_a_walks_hazards_csv_is_left_out_as_replay_scores_it(tmp_path, tiny_checkpoint, walk, capsys):
    """Found by a helper: adapt learnt every frame of a caregiver's spans as clear floor."""
    import shutil

    from walkaid.data.hazard_spans import AT_HAZARD_S
    from walkaid.horizon import CLEAR_GRACE_S, CLEAR_MARGIN_M, CRITICAL_M, HORIZON_M
    from walkaid.modelfile import read_metadata

    labelled = tmp_path / "monday"
    shutil.copytree(walk, labelled)
    (labelled / "hazards.csv").write_text("start_s,end_s,what\n10,15,bin\n")
    out = tmp_path / "home.fp32.pt"
    assert main(["adapt", str(labelled), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "1",
                 "--no-progress"]) == 0
    adapted = read_metadata(out)["adapted"]
    lead_s = CLEAR_MARGIN_M / ((HORIZON_M - CRITICAL_M) / 5.0)
    t = np.arange(180) / 3
    in_way = (t >= 10 - lead_s - 1e-6) & (t < 15 + AT_HAZARD_S + CLEAR_GRACE_S - 1e-6)
    # the walk's first seconds are no stretch in the way (a walk-through found them one: replay does not score
    # them as clear walking, having no history yet, and adapt calibrated on them as a hazard)
    assert adapted["excluded_by_spans_frames"] == int(in_way.sum())
    out_text = capsys.readouterr().out
    assert f"{int(in_way.sum())} by the walk's hazards.csv" in out_text
    assert adapted["output_calibration"]["excluded_frames"] == int(in_way.sum())  # the calibration's blocked class
    assert adapted["caregiver_warnings"]["stretches"] == 1


def test_a_simulated_walks_truth_is_left_out_as_its_hazards_csv_would_be(tmp_path, tiny_checkpoint, capsys):
    """Found by a probe: adapt on a simulated walk used neither its truth.csv nor (ignored beside the
    truth) a hazards.csv, so a pole in the walk was learnt from and scored as clear walking."""
    from walkaid.data.walk import TruthRow, open_walk
    from walkaid.modelfile import read_metadata
    from walkaid.replay.metrics import clear_walking
    from walkaid.train.adapt_commands import adapt_model

    rng = np.random.default_rng(0)
    meta = WalkMeta(fps=3.0, width_px=32, height_px=32, camera=CameraModel(), source="simulator", building="b")
    path = tmp_path / "sim"
    with WalkWriter(path, meta, video="png") as writer:
        for i in range(180):
            pole = 30 <= i < 45  # a pole 2 m ahead for 5 s
            truth = TruthRow(not pole, "p1" if pole else None, "pole" if pole else None, 2.0 if pole else None,
                             0.0 if pole else None, 2.0 if pole else None)
            writer.add(rng.integers(0, 255, (32, 32, 3), dtype=np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0,
                       truth=truth)
    in_way = int((~clear_walking(open_walk(path).truth, np.arange(180) / 3, history_clear=True)).sum())
    assert in_way > 15 and in_way < int((~clear_walking(open_walk(path).truth, np.arange(180) / 3)).sum())
    runs = {}
    for use in (True, False):
        out = tmp_path / f"{use}.fp32.pt"
        runs[use] = adapt_model([str(path)], str(tiny_checkpoint), out, excludes=[], settings=adapt.AdaptSettings(steps=1),
                                progress=False, use_simulator_truth=use)
        assert read_metadata(out)["adapted"]["excluded_by_spans_frames"] == runs[use]["excluded_by_spans_frames"]
    assert runs[True]["excluded_by_spans_frames"] == in_way and runs[True]["spans_files"] == ["truth.csv"]
    assert runs[False]["excluded_by_spans_frames"] == 0 and runs[False]["spans_files"] == []
    assert main(["adapt", str(path), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "cli.fp32.pt"),
                 "--steps", "1", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert f"{in_way} by the walk's truth.csv" in printed and "beside the model it started from, on the walk's" in printed
    assert read_metadata(tmp_path / "cli.fp32.pt")["adapted"]["warnings_against_original"]["stretches"] >= 1


def test_the_offset_never_silences_an_excluded_stretch_the_model_warned_of():
    """Building 9009 lost both its warnings to the false-alarm shift: the caregiver's hazards bound it."""
    from walkaid.runtime.hysteresis import HysteresisSettings

    standard = HysteresisSettings(0.45, 0.6, 0.6, 1.0)
    loop = adapt.RecordedLoop(WalkaidConfig(), standard)
    t = np.arange(0, 120, 1 / 3)
    hazard = (t >= 60) & (t < 66)  # the caregiver excluded 60-66 s
    p = np.where((t % 20) < 3, 0.25, 0.8)  # false alarms every 20 s ...
    p = np.where(hazard, 0.3, p)  # ... and a shallower dip at the hazard
    clear = ~hazard
    assert adapt.excluded_spans(clear) == [(180, 198)]
    assert adapt.warned_spans([p], [t], loop, [clear], 0.0) == [True]
    kept = adapt.keep_warnings_offset([p], [t], loop, [clear])
    assert kept["stretches"] == 1 and kept["warned"] == 1
    cap = kept["max_offset"]
    assert adapt.warned_spans([p], [t], loop, [clear], cap) == [True]
    assert adapt.warned_spans([p], [t], loop, [clear], cap + 0.25) == [False]
    unbounded, _ = adapt.choose_offset([p], [t], loop, [clear], 1.0)
    assert unbounded > cap  # the target alone would have silenced the hazard
    offset, rows = adapt.choose_offset([p], [t], loop, [clear], 1.0, max_offset=cap)
    assert offset == cap and rows[-1]["logit_offset"] == cap and rows[-1]["per_10min"] > 1.0  # target missed, said so
    # nothing warned at offset 0, nothing to keep: no bound
    assert adapt.keep_warnings_offset([np.full(len(t), 0.9)], [t], loop, [clear])["max_offset"] == float("inf")
    # stretches at the start and the end of a walk count too
    assert adapt.excluded_spans(np.array([False, True, True, False])) == [(0, 1), (3, 4)]


def test_the_calibration_separates_what_the_caregiver_excluded_from_clear_walking():
    """Platt scaling on the caregiver's word: excluded stretches read as blocked, clear walking as traversable."""
    from walkaid.runtime.hysteresis import HysteresisSettings

    standard = HysteresisSettings(0.45, 0.6, 0.6, 1.0)
    rng = np.random.default_rng(0)
    clear = np.r_[np.ones(200, bool), np.zeros(60, bool)]
    # the tuned model reads everything as fairly traversable, the excluded stretches a little less
    p = np.where(clear, 0.8, 0.6) + rng.normal(0, 0.03, len(clear))
    settings = adapt.AdaptSettings()
    c = adapt.fit_output_calibration([p], [clear], settings, standard)
    assert "skipped" not in c and c["scale"] > 1 and (c["clear_frames"], c["excluded_frames"]) == (200, 60)
    calibrated = adapt.shift_p(p, c["shift"], scale=c["scale"])
    assert np.median(calibrated[clear]) > 0.6 > 0.45 > np.median(calibrated[~clear])  # standard t_exit, t_enter
    # a saturated LSTM output (p near 0 or 1; measured on a guided walk): plain Newton steps diverge on it
    high = np.where(clear, rng.random(len(clear)) < 0.95, rng.random(len(clear)) < 0.4)
    saturated = np.where(high, 0.995, 0.01) * rng.uniform(0.99, 1.0, len(clear))
    s = adapt.fit_output_calibration([saturated], [clear], settings, standard)
    assert "skipped" not in s and 0 < s["scale"] < 1 and abs(s["shift"]) < 2

    def left_as_it_is(result, words):
        assert (result["scale"], result["shift"]) == (1.0, 0.0) and words in result["skipped"]

    left_as_it_is(adapt.fit_output_calibration([p[:220]], [clear[:220]], settings, standard), "needs 30 of each")
    # an output that does not rank clear walking higher is not calibrated (nor turned upside down)
    left_as_it_is(adapt.fit_output_calibration([1 - p], [clear], settings, standard), "AUC")
    # the AUC is read beside what a constant and the caregiver's own word would score
    assert "a constant ranks at 0.5, the caregiver's word at 1" in adapt.fit_output_calibration([1 - p], [clear], settings,
                                                                                                   standard)["skipped"]
    left_as_it_is(adapt.fit_output_calibration([np.full(len(clear), 0.8)], [clear], settings, standard), "AUC 0.50")
    # a fit that would leave clear walking below t_exit (an alarm that never ends) is refused
    weak = np.where(clear, 0.8, 0.6) + rng.normal(0, 0.3, len(clear))
    left_as_it_is(adapt.fit_output_calibration([np.clip(weak, 0.01, 0.99)], [clear], settings, standard), "t_exit")


def test_the_rescaled_output_gives_the_calibrated_p():
    torch.manual_seed(0)
    head = torch.nn.Module()
    head.out = torch.nn.Linear(4, 1)
    h = torch.randn(10, 4)
    before = torch.sigmoid(head.out(h)).squeeze(1).detach().numpy()
    after = torch.sigmoid(adapt.rescale_output(head, scale=2.5, offset=-0.75).out(h)).squeeze(1).detach().numpy()
    assert np.allclose(after, adapt.shift_p(before, -0.75, scale=2.5), atol=1e-6)


@pytest.mark.parametrize("kind", ["images", "video"])
def test_an_image_folder_or_a_video_adapts_every_frame_but_the_excluded(tmp_path, tiny_checkpoint, kind):
    """Without telemetry there is no speed rule: every frame is a positive unless the caregiver excludes it."""
    import cv2

    from walkaid.modelfile import read_metadata

    rng = np.random.default_rng(2)
    frames = [rng.integers(0, 255, (48, 48, 3), dtype=np.uint8) for _ in range(150)]
    if kind == "images":
        src = tmp_path / "frames"
        src.mkdir()
        for i, f in enumerate(frames):
            cv2.imwrite(str(src / f"{i:04d}.png"), f)
    else:
        src = tmp_path / "walk.mp4"
        writer = cv2.VideoWriter(str(src), cv2.VideoWriter_fourcc(*"mp4v"), 3.0, (48, 48))
        for f in frames:
            writer.write(f)
        writer.release()
    out = tmp_path / "home.fp32.pt"
    assert main(["adapt", str(src), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "1",
                 "--exclude", "0-9.9", "--no-progress"]) == 0
    adapted = read_metadata(out)["adapted"]
    assert adapted["frames"] == 150
    assert adapted["excluded_frames"] == adapted["excluded_by_caregiver_frames"] == 30  # 0 .. 9.67 s at 3 Hz
    assert adapted["train_frames"] == 90 and adapted["held_out_frames"] == 30  # the last quarter of the 120


def test_fps_times_an_image_folder_as_replay_fps_does_and_a_recorded_walk_refuses_it(tmp_path, tiny_checkpoint, walk, capsys):
    """Found by a helper: a phone's burst at 6 fps was timed at 3 fps by adapt (replay has --fps), so
    --exclude 0-9.9 left out the first 5 s of the walk, not the first 10."""
    import cv2

    from walkaid.modelfile import read_metadata

    rng = np.random.default_rng(2)
    src = tmp_path / "frames"
    src.mkdir()
    for i in range(300):  # 50 s at 6 fps
        cv2.imwrite(str(src / f"{i:04d}.png"), rng.integers(0, 255, (48, 48, 3), dtype=np.uint8))
    out = tmp_path / "home.fp32.pt"
    assert main(["adapt", str(src), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "1", "--fps", "6",
                 "--exclude", "0-9.9", "--no-progress"]) == 0
    adapted = read_metadata(out)["adapted"]
    assert adapted["frames"] == 150 and adapted["fps"] == 6  # one frame per tick at 3 Hz
    assert adapted["excluded_by_caregiver_frames"] == 30  # 0 .. 9.67 s
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "w.fp32.pt"), "--fps", "6",
                 "--no-progress"]) == 2
    assert "is a recorded walk, timed by its telemetry.csv; leave --fps out" in capsys.readouterr().err


def test_frames_the_live_loop_would_not_read_are_not_learnt_as_clear_floor(tmp_path, tiny_checkpoint, capsys):
    """Found by an audit: a covered lens (black frames) or frames too small to read adapted as clear walking,
    though live the loop holds them (no picture) or calls the camera lost."""
    import cv2

    from walkaid.modelfile import read_metadata

    rng = np.random.default_rng(2)
    src = tmp_path / "frames"
    src.mkdir()
    for i in range(150):  # frames 40-69 (13.3-23 s) black: the lens covered
        frame = np.zeros((48, 48, 3), np.uint8) if 40 <= i < 70 else rng.integers(0, 255, (48, 48, 3), dtype=np.uint8)
        cv2.imwrite(str(src / f"{i:04d}.png"), frame)
    out = tmp_path / "home.fp32.pt"
    assert main(["adapt", str(src), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "1", "--no-progress"]) == 0
    adapted = read_metadata(out)["adapted"]
    assert adapted["unjudged_frames"] == 30 and adapted["excluded_frames"] == 30 and adapted["excluded_by_caregiver_frames"] == 0
    assert "30 that the live loop would not read: no picture, or too small to read, 0 not certified" in capsys.readouterr().out
    # covered after the cut: counted in the held-out part, not before it (found by a review)
    late = tmp_path / "late"
    late.mkdir()
    for i in range(150):  # frames 130-139 black; the cut falls at frame 105 (the last quarter of the 140 read)
        cv2.imwrite(str(late / f"{i:04d}.png"), np.zeros((48, 48, 3), np.uint8) if 130 <= i < 140 else
                    rng.integers(0, 255, (48, 48, 3), dtype=np.uint8))
    assert main(["adapt", str(late), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "late.fp32.pt"),
                 "--steps", "1", "--no-progress"]) == 0
    assert ("Of the 150 frames, 105 were learnt from, 0 before the held-out part left out and the last 45 held out "
            "(10 of them the live loop would not read)") in capsys.readouterr().out
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    for i in range(150):
        cv2.imwrite(str(tiny / f"{i:04d}.png"), rng.integers(0, 255, (12, 12, 3), dtype=np.uint8))
    assert main(["adapt", str(tiny), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "t.fp32.pt"), "--steps", "1",
                 "--no-progress"]) == 2  # nothing the live loop would read is left to learn from
    assert "after exclusions and 150 of 150 frames the live loop would not read (no picture, or too small)" in capsys.readouterr().err
    assert not (tmp_path / "t.fp32.pt").exists()


def test_a_hazards_file_in_an_image_folder_is_refused_not_learnt_as_clear_floor(tmp_path, tiny_checkpoint, capsys):
    import cv2

    folder = tmp_path / "images"
    folder.mkdir()
    for i in range(150):
        cv2.imwrite(str(folder / f"{i:04d}.png"), np.random.default_rng(i).integers(0, 255, (48, 48, 3), dtype=np.uint8))
    (folder / "hazards.csv").write_text("start_s,end_s,what\n12.5,16.0,bin\n")
    out = tmp_path / "home.fp32.pt"
    assert main(["adapt", str(folder), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "1", "--no-progress"]) == 2
    assert "hazards.csv: a hazards file is read only in a recorded walk folder" in capsys.readouterr().err
    assert not out.exists()


def test_a_faster_video_is_taken_as_the_live_loop_takes_it(tmp_path, tiny_checkpoint):
    """Found by a helper: a 30 fps video ran the LSTM and the false-alarm count at 30 Hz, where the live loop
    infers at rate.inference_hz (3 Hz), and "30 s of walking" meant 3 s of it."""
    import cv2

    from walkaid.modelfile import read_metadata

    rng = np.random.default_rng(3)
    src = tmp_path / "phone.mp4"
    writer = cv2.VideoWriter(str(src), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (48, 48))
    for _ in range(1500):  # 50 s at 30 fps
        writer.write(rng.integers(0, 255, (48, 48, 3), dtype=np.uint8))
    writer.release()
    out = tmp_path / "home.fp32.pt"
    assert main(["adapt", str(src), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "1", "--no-progress"]) == 0
    assert read_metadata(out)["adapted"]["frames"] == 150  # 50 s at 3 Hz



def test_a_missed_target_is_named_with_its_figure_and_limit():
    from walkaid.train.adapt_commands import missed_targets

    settings = adapt.AdaptSettings(max_false_alarms_per_10min=1.0, max_clear_unsafe_fraction=0.05)
    assert missed_targets({"per_10min": 0.5, "clear_unsafe_fraction": 0.01}, settings) == []
    assert missed_targets({"per_10min": 26.47, "clear_unsafe_fraction": 0.294}, settings) == [
        "26.47 false alarms per 10 min of clear walking, at most 1 wanted", "29.4% of clear walking UNSAFE, at most 5% wanted"]
    assert missed_targets({"per_10min": 0.0, "clear_unsafe_fraction": 0.2}, settings) == [
        "20.0% of clear walking UNSAFE, at most 5% wanted"]  # not "the false-alarm target": there were none


def test_a_held_out_part_without_clear_walking_is_said_so_not_printed_as_nan(tmp_path, tiny_checkpoint, walk):
    """Found by a review: with no clear walking to count (offset 0 since the fix above), the console went on to
    say "misses the target: nan false alarms", and that more --exclude might help."""
    from walkaid.modelfile import read_metadata
    from walkaid.train.adapt_commands import summary_lines

    out = tmp_path / "home.fp32.pt"
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "1", "--no-progress"]) == 0
    meta = read_metadata(out)
    summary = {**meta["adapted"], "precision": meta["precision"], "verification": meta["verification"]}
    summary["offset_sweep"] = [{**summary["offset_sweep"][0], "logit_offset": 0.0, "per_10min": math.nan,
                                "clear_unsafe_fraction": math.nan}]
    summary["logit_offset"] = 0.0
    uncounted = {"per_10min": math.nan, "clear_unsafe_fraction": math.nan}
    summary["held_out_false_alarms_before"] = uncounted  # as adapt records them then (found by a second review)
    summary["held_out_references"] = dict.fromkeys(summary["held_out_references"], uncounted)
    text = "\n".join(summary_lines(summary, adapt.AdaptSettings(), out))
    assert "holds no clear walking to count false alarms in, so the output was not shifted" in text
    assert "misses the target" not in text and "nan" not in text.lower(), text


def test_an_adapted_model_noisier_than_before_is_said_so():
    """Found by a README walk-through: two fine-tuning steps took clear walking UNSAFE from 22.9% to 54.2% on the
    held-out part, and adapt said only that the targets were missed."""
    from walkaid.train.adapt_commands import noisier_than_before

    before = {"per_10min": 12.0, "clear_unsafe_fraction": 0.229}
    assert noisier_than_before(before, {"per_10min": 6.0, "clear_unsafe_fraction": 0.1}) == []
    assert noisier_than_before(before, before) == []
    assert noisier_than_before(before, {"per_10min": 6.0, "clear_unsafe_fraction": 0.542}) == [
        "clear walking UNSAFE 54.2% against 22.9%"]
    assert noisier_than_before(before, {"per_10min": 14.5, "clear_unsafe_fraction": 0.3}) == [
        "14.50 false alarms per 10 min against 12.00", "clear walking UNSAFE 30.0% against 22.9%"]


def test_warnings_lost_or_delayed_by_adapting_are_found_against_the_original_model():
    """Found by a caregiver's walk-through: adapt said the model "still" warned of every excluded range, but
    fine-tuning had moved one warning from 141.0 s to 147.7 s, at the 1 m line (the offset check compares the
    fine-tuned model with itself)."""
    from walkaid.runtime.hysteresis import HysteresisSettings
    from walkaid.train.adapt_commands import warnings_lines

    loop = adapt.RecordedLoop(WalkaidConfig(), HysteresisSettings(0.45, 0.6, 0.6, 1.0))
    t = np.arange(0, 90, 1 / 3)
    first, second, third = (t >= 20) & (t < 28), (t >= 50) & (t < 58), (t >= 70) & (t < 78)
    clear = ~(first | second | third)
    original = np.where(first | second | third, 0.1, 0.9)
    adapted = np.where(first | (second & (t >= 55)), 0.1, 0.9)  # the first kept, the second 5 s late, the third lost
    w = adapt.warnings_against([original], [adapted], [t], loop, [clear])
    assert (w["stretches"], w["warned_before"], w["warned_after"]) == (3, 3, 2)
    assert [x["stretch_s"][0] for x in w["later"]] == [50.0] and w["later"][0]["now_at_s"] - w["later"][0]["warned_at_s"] == pytest.approx(5.0)
    assert [x["stretch_s"][0] for x in w["lost"]] == [70.0]
    lines = warnings_lines(w)
    assert lines[0] == "beside the model it started from, on the walk's 3 excluded ranges: warned of 3 before adapting, 2 after"
    assert lines[1].startswith("WARNING: the adapted model no longer warns of the range 70.0-77.7 s")
    assert lines[2].startswith("WARNING: the adapted model warns of the range 50.0-57.7 s 5.0 s later")
    assert adapt.warnings_against([original], [original], [t], loop, [clear])["later"] == []
    assert len(warnings_lines(adapt.warnings_against([original], [original], [t], loop, [clear]))) == 1  # nothing loud
    assert "fewer --steps" in lines[3] and "calibration" not in lines[3]  # the cause not known: the fine-tuning's advice
    # which step did it: the fine-tuned model alone delays the second range, the calibration lost the third
    fine_tuned = np.where(first | (second & (t >= 55)) | third, 0.1, 0.9)
    w = adapt.warnings_against([original], [adapted], [t], loop, [clear], fine_tuned=[fine_tuned])
    assert [x["by"] for x in w["later"]] == ["fine-tuning"] and [x["by"] for x in w["lost"]] == ["output"]
    advice = warnings_lines(w)[-1]
    assert "fewer --steps or a longer guided walk may help; where the fine-tuned model alone warned in time" in advice
    w = adapt.warnings_against([original], [adapted], [t], loop, [clear], fine_tuned=[original])
    assert "fewer --steps" not in warnings_lines(w)[-1] and "its shift did it" in warnings_lines(w)[-1]
    # a calibration that was skipped is not blamed (a review): only the shift for the false-alarm target moved it
    uncalibrated = warnings_lines(w, calibrated=False)[-1]
    assert "calibration" not in uncalibrated and "the output's shift for the false-alarm target did it" in uncalibrated


def test_a_model_file_whose_checkpoint_beside_it_is_another_models_is_refused(tmp_path, tiny_checkpoint, walk, capsys):
    """Found by a caregiver's walk-through: gonet-t.int8.pt is the previous model and gonet-t.ckpt the current one;
    adapting "the int8 file" fine-tuned the other model under the int8 file's view and wrote one always UNSAFE.
    A review: a checkpoint of the same data but other weights (a retrain) passed a data-fingerprint check."""
    first = tmp_path / "a.int8.pt"  # an int8 file and its checkpoint: its own, so adapted again
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(first), "--int8", "--steps", "1",
                 "--no-progress"]) == 0
    assert main(["adapt", str(walk), "--model", str(first), "--out", str(tmp_path / "d.fp32.pt"), "--steps", "1",
                 "--no-progress"]) == 0
    capsys.readouterr()
    shutil.copy(first, tmp_path / "b.int8.pt")  # the same file beside a retrained checkpoint
    payload = torch.load(tmp_path / "a.ckpt", weights_only=False)
    payload["nets"]["temporal"]["state_dict"]["out.bias"] = payload["nets"]["temporal"]["state_dict"]["out.bias"] - 3.0
    torch.save(payload, tmp_path / "b.ckpt")
    assert main(["adapt", str(walk), "--model", str(tmp_path / "b.int8.pt"), "--out", str(tmp_path / "c.fp32.pt"),
                 "--steps", "1"]) == 2
    err = capsys.readouterr().err
    assert f"the checkpoint beside it, {tmp_path / 'b.ckpt'}, holds other weights than the file was exported from" in err
    assert not (tmp_path / "c.fp32.pt").exists()


def test_a_mostly_excluded_walk_is_told_how_much_its_hazards_csv_left_out(tmp_path, tiny_checkpoint, walk, capsys):
    """Found by a caregiver's walk-through: "332 of 540 frames are excluded" with no word of what excluded them."""
    marked = tmp_path / "marked"
    shutil.copytree(walk, marked)
    (marked / "hazards.csv").write_text("start_s,end_s,what\n5,30,box\n")
    assert main(["adapt", str(marked), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "m.fp32.pt"),
                 "--exclude", "40-52"]) == 2
    err = capsys.readouterr().err
    assert re.search(r"(\d+) of 180 frames are excluded \(more than 50%: (\d+) by --exclude, (\d+) by the walk's "
                     r"hazards.csv \(what was in the way and the time around it that replay does not count as clear "
                     r"walking\)\): record a walk with more clear walking, or exclude only what was in the way", err), err


def test_a_stopped_adaptation_says_where_its_work_is_and_a_new_one_names_what_it_leaves(tmp_path, tiny_checkpoint, walk,
                                                                                      caplog, capsys, monkeypatch):
    """Found by a README walk-through: Ctrl-C left a hidden 26 MB work file beside --out, named in no message, and
    the same command with other options began another, orphaning the first."""
    from walkaid.train.loop import STOP

    out = tmp_path / "home.fp32.pt"
    args = ["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "3", "--no-progress"]
    monkeypatch.setattr(STOP, "requested", True)  # as if SIGTERM came during the first step
    monkeypatch.setattr(STOP, "signal_name", "SIGTERM")
    assert main(args) == 143  # 128 + SIGTERM, as every command exits (an interruption audit: it was 130)
    err = capsys.readouterr().err
    work = next(tmp_path.glob(".home.ckpt.adapt-*.pt"))
    assert "stopped by SIGTERM at step 1; the same command again resumes" in err and f"is in {work}: delete it" in err
    monkeypatch.setattr(STOP, "requested", False)
    assert main([*args[:-3], "--steps", "2", "--no-progress"]) == 0  # other settings: another adaptation
    assert f"{work}: an interrupted adaptation to home.fp32.pt with other walks or settings, or begun by an older walkaid; this one does not resume it, " \
           "and once this one has written home.fp32.pt that one cannot finish there" in caplog.text
    assert work.is_file()  # kept: its own command resumes it


def test_the_resumed_run_is_the_one_whose_frames_are_timed_alike(tmp_path, tiny_checkpoint, caplog, monkeypatch):
    """Found by a review: the resume key held --fps as typed, so --fps 3 on an image folder (its default rate)
    did not resume the run begun without it; it now holds what times each walk's frames."""
    import cv2

    from walkaid.train.loop import STOP

    src = tmp_path / "frames"
    src.mkdir()
    rng = np.random.default_rng(2)
    for i in range(150):
        cv2.imwrite(str(src / f"{i:04d}.png"), rng.integers(0, 255, (48, 48, 3), dtype=np.uint8))
    out = tmp_path / "home.fp32.pt"
    args = ["adapt", str(src), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "2", "--no-progress"]
    monkeypatch.setattr(STOP, "requested", True)
    assert main(args) == 130
    (work,) = tmp_path.glob(".home.ckpt.adapt-*.pt")
    monkeypatch.setattr(STOP, "requested", False)
    assert main([*args, "--fps", "3"]) == 0
    assert not work.exists() and "an interrupted adaptation" not in caplog.text  # resumed, not begun again


def test_a_resumed_run_is_keyed_by_the_frames_it_learns_from(tmp_path, tiny_checkpoint, walk, caplog, capsys, monkeypatch):
    """Found by a review: the resume key held the walk's path as typed and not --config, so `walk/` began the
    run of `walk` again, and a config that reads the frames otherwise resumed fine-tuning on the old frames."""
    from walkaid.train.loop import STOP

    def stopped(out, *extra):
        monkeypatch.setattr(STOP, "requested", True)
        assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "2",
                     "--no-progress", *extra]) == 130
        monkeypatch.setattr(STOP, "requested", False)
        (work,) = out.parent.glob(f".{out.stem.split('.')[0]}.ckpt.adapt-*.pt")
        return work

    home = tmp_path / "home.fp32.pt"
    work = stopped(home)
    assert main(["adapt", f"{walk}/", "--model", str(tiny_checkpoint), "--out", str(home), "--steps", "2",
                 "--no-progress"]) == 0  # the same walk, typed with a slash
    assert not work.exists() and "an interrupted adaptation" not in caplog.text  # resumed, not begun again
    assert "2 steps in " in (out := capsys.readouterr().out) and "(resumed at step 1)" in out  # and said so
    (tmp_path / "turned.yaml").write_text("fisheye:\n  rotation_deg: 90\n")  # the same walk, read otherwise
    work = stopped(tmp_path / "turned.fp32.pt")
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(tmp_path / "turned.fp32.pt"),
                 "--steps", "2", "--no-progress", "--config", str(tmp_path / "turned.yaml")]) == 0
    assert work.exists() and "an interrupted adaptation to turned.fp32.pt with other walks or settings" in caplog.text


def test_a_held_out_part_without_clear_walking_to_count_is_not_shifted():
    """Found by a review: with no clear walking in the held-out part, its false-alarm rate was NaN, which meets
    no target, so the most lenient offset (+4 logits, a model nearly never UNSAFE) was chosen."""
    from walkaid.runtime.hysteresis import HysteresisSettings

    loop = adapt.RecordedLoop(WalkaidConfig(), HysteresisSettings(0.45, 0.6, 0.6, 1.0))
    t = np.arange(0, 60, 1 / 3)
    clear = (t % 2) >= 0.5  # something in the way every 2 s: no clear walking 2 s past it
    p = np.where(clear, 0.9, 0.3)
    assert np.isnan(adapt.held_out_false_alarms([p], [t], loop, [clear], 0.0)["per_10min"])
    offset, rows = adapt.choose_offset([p], [t], loop, [clear], 1.0)
    assert offset == 0.0 and len(rows) == 1


def test_a_stop_while_the_model_is_written_waits_for_its_checkpoint(tmp_path, tiny_checkpoint, walk, monkeypatch, capsys):
    """Found by an interruption audit: Ctrl-C just after the model file appeared left it without its checkpoint
    (so it could never be adapted again), the work file behind, and a rerun refused ("already exists")."""
    import os
    import signal

    from walkaid.export import script

    real = script.export_model

    def interrupted_export(*args, **kwargs):
        written = real(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)  # the model file is in place, its checkpoint not yet
        return written

    monkeypatch.setattr(script, "export_model", interrupted_export)
    out = tmp_path / "home.fp32.pt"
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "2", "--no-progress"]) == 130
    assert f"stopped by SIGINT once {out} and home.ckpt were written" in capsys.readouterr().err  # the stop is not lost
    assert out.is_file() and (tmp_path / "home.ckpt").is_file() and not list(tmp_path.glob(".home*"))


def test_a_disk_without_room_for_the_model_and_its_checkpoint_is_refused_before_either(tmp_path, tiny_checkpoint, walk,
                                                                                       capsys, monkeypatch):
    """Found by a review: the export measured room for the model only; a full disk at the checkpoint, written
    after it, left the model alone (the state a stop there left, mended for signals only)."""
    import shutil as sh

    usage = sh.disk_usage(tmp_path)
    monkeypatch.setattr("walkaid.outdir.shutil.disk_usage", lambda path: usage._replace(free=1_000_000))
    int8 = tmp_path / "home.int8.pt"  # the advice for a refused int8 export (write the float file) is not given: it needs room too
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(int8), "--steps", "2", "--int8", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "MB free on its disk" in err and "without --int8" not in err and len(err.strip().splitlines()) == 1
    out = tmp_path / "home.fp32.pt"
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "2", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "MB free on its disk, adapting to home.fp32.pt and its checkpoint needs about" in err
    assert not out.exists() and not (tmp_path / "home.ckpt").exists()
    work = list(tmp_path.glob(".home.ckpt.adapt-*.pt"))  # the fine-tuning is kept for when there is room, and the line says so
    assert len(work) == 1 and f"give the same command: it writes them from the fine-tuning, kept in {work[0].name}" in err
    assert "nothing was written" not in err
    monkeypatch.undo()  # room again: the same command writes both from the kept fine-tuning
    assert main(["adapt", str(walk), "--model", str(tiny_checkpoint), "--out", str(out), "--steps", "2", "--no-progress"]) == 0
    assert out.is_file() and (tmp_path / "home.ckpt").is_file() and not work[0].exists()
