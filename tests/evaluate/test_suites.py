"""Each suite on tiny data through the CLI: well-formed outputs, honest gaps, one-line errors."""

import json

import cv2
import numpy as np
import pytest
import torch

from walkaid.cli import main
from walkaid.evaluate.commands import SUITES
from walkaid.errors import UserError

from .helpers import make_image_tree


def _outputs(out, pngs):
    """results.md / results.json parse and every PNG decodes (and stays small)."""
    md = (out / "results.md").read_text()
    data = json.loads((out / "results.json").read_text())
    assert md.startswith("# ") and f"Regenerate: `{data['command']}`" in md
    assert data["data_fingerprints"] and data["format"] == "walkaid-evaluation/1"
    for name in pngs:
        assert name in data["figures"] and f"]({name})" in md
        assert cv2.imread(str(out / name)) is not None and (out / name).stat().st_size < 300_000
    return md, data


def _rows(data, title_start):
    return next(t for t in data["tables"] if t["title"].startswith(title_start))["rows"]


def test_data_efficiency_trains_one_head_per_size_and_says_when_labels_run_out(mono_run, tmp_path):
    out = tmp_path / "de"
    assert main(["evaluate", "data-efficiency", "--run", str(mono_run), "--sizes", "10,40,5000", "--repeats", "2", "--out", str(out)]) == 0
    md, data = _outputs(out, ["accuracy_vs_labels.png"])
    rows = _rows(data, "GONet")
    assert [r["requested"] for r in rows] == [10, 40, 5000]
    assert rows[0]["used"] == 10 and rows[0]["positive"] == rows[0]["negative"] == 5
    assert rows[2]["used"] < 5000 and "only" in md  # the shortfall is stated
    assert len(data["runs"]) == 6 and {r["seed"] for r in data["runs"]} == {0, 1}
    for r in rows:  # each size's accuracy is the mean of its repeats, each scored on the same test frames
        repeats = [run["test"] for run in data["runs"] if run["requested"] == r["requested"]]
        assert r["accuracy"] == pytest.approx(np.mean([t["accuracy"] for t in repeats]))
        assert all(t["accuracy"] == pytest.approx((t["tp"] + t["tn"]) / t["frames"]) for t in repeats)
        assert len({t["frames"] for t in repeats}) == 1
        assert r["balanced"] == pytest.approx(np.mean([t["balanced_accuracy"] for t in repeats]))
    floors = {r["policy"]: r for r in _rows(data, "The floors")}
    assert floors["always traversable"]["balanced"] == floors["always untraversable"]["balanced"] == 0.5
    assert floors["the truth"]["accuracy"] == floors["the truth"]["balanced"] == 1.0
    frames, positives = data["runs"][0]["test"]["frames"], data["runs"][0]["test"]["positive"]
    assert floors["always traversable"]["accuracy"] == pytest.approx(positives / frames)


def test_mono_gives_every_row_with_speed_and_size_and_a_resnet_row_from_a_weights_file(mono_run, tmp_path):
    from walkaid.evaluate.resnet import ResNet

    weights = tmp_path / "r50.pt"
    torch.save(ResNet(50).state_dict(), weights)
    out = tmp_path / "mono"
    assert main(["evaluate", "mono", "--run", str(mono_run), "--latent-steps", "20", "--latent-frames", "16",
                 "--baseline-minutes", "0.02", "--resnet50", str(weights), "--resnet-size", "32", "--out", str(out)]) == 0
    md, data = _outputs(out, ["accuracy_vs_speed.png"])
    rows = {r["method"]: r for r in _rows(data, "Test accuracy")}
    gonet = [m for m in rows if m.startswith("GONet ")]
    assert len(gonet) == 7 and any(m.startswith("ResNet-50") for m in rows)
    assert "ResNet-152" in md and "no ImageNet weights" in md  # listed as not produced, no number
    references = {m: rows.pop(m) for m in ("always traversable (floor)", "always blocked (floor)", "the truth (ceiling)")}
    # the latent search rows, scored on a sample, have the floors and the ceiling of that sample beside them
    sample = {m: rows.pop(f"{m}, on the latent search sample") for m in references}
    latent = [r for m, r in rows.items() if m.startswith("latent search")]
    assert len(latent) == 2 and all((r["frames"], r["positive"]) == (sample["the truth (ceiling)"]["frames"],
                                                                    sample["the truth (ceiling)"]["positive"]) for r in latent)
    assert sample["the truth (ceiling)"]["frames"] < references["the truth (ceiling)"]["frames"]
    assert sample["always traversable (floor)"]["accuracy"] == sample["the truth (ceiling)"]["positive"] / latent[0]["frames"]
    for r in rows.values():
        assert r["accuracy"] == pytest.approx((r["tp"] + r["tn"]) / r["frames"]) and r["hz"] > 0 and r["params"] > 0
    assert rows["GONet R+D+F"]["params"] > rows["GONet R"]["params"]
    assert references["always traversable (floor)"]["balanced_accuracy"] == 0.5
    assert references["always blocked (floor)"]["negative_accuracy"] == 1.0
    assert references["the truth (ceiling)"]["accuracy"] == references["the truth (ceiling)"]["balanced_accuracy"] == 1.0


def test_stereo_lists_the_rows_it_cannot_produce(stereo_run, mono_run, tmp_path):
    out = tmp_path / "stereo"
    assert main(["evaluate", "stereo", "--run", str(stereo_run), "--out", str(out)]) == 0
    md, data = _outputs(out, ["accuracy.png"])
    produced = {r["method"] for r in _rows(data, "Test split")}
    assert {"disparity (StereoSGBM) + 2 FC", "GONet+S", "GONet+S + re-annotation", "GONet+TS"} <= produced
    missing = {u["row"] for u in data["unavailable"]}
    assert {"RGB-D GONet", "GONet", "GONet+T"} <= missing and not missing & produced
    out2 = tmp_path / "stereo2"
    assert main(["evaluate", "stereo", "--run", str(stereo_run), "--mono-run", str(mono_run), "--out", str(out2)]) == 0
    rows = {r["method"]: r for r in _rows(json.loads((out2 / "results.json").read_text()), "Test split")}
    assert {"GONet", "GONet + re-annotation", "GONet+T"} <= set(rows)
    assert len({r["frames"] for r in rows.values()}) == 1  # every row on the same test frames
    for r in rows.values():
        assert r["tp"] + r["fn"] + r["tn"] + r["fp"] == r["frames"]
    floors = [rows["always traversable (floor)"], rows["always blocked (floor)"]]
    assert [f["balanced_accuracy"] for f in floors] == [0.5, 0.5] and rows["the truth (ceiling)"]["balanced_accuracy"] == 1.0
    assert floors[0]["accuracy"] == pytest.approx(floors[0]["positive"] / floors[0]["frames"])


def test_stereo_refuses_a_mono_run_that_sees_another_view(stereo_run, mono_run, tmp_path, capsys):
    import shutil

    data = json.loads((stereo_run / "run.json").read_text())["dataset"]
    narrowed = tmp_path / "stereo-view"
    shutil.copytree(data, narrowed)
    meta = json.loads((narrowed / "dataset.json").read_text())
    (narrowed / "dataset.json").write_text(json.dumps({**meta, "view": {"fov_deg": 70.0, "pitch_deg": 20.0}}))
    out = tmp_path / "stereo"
    assert main(["evaluate", "stereo", "--run", str(stereo_run), "--data", str(narrowed), "--mono-run", str(mono_run),
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "the whole lens" in err and "a 70° view pitched 20° down" in err and "--view-fov" in err
    assert not (out / "results.md").exists()


def test_stereo_mono_rows_read_another_build_of_the_same_frames_and_refuse_other_frames(stereo_run, mono_run, tmp_path, capsys):
    import shutil

    data = json.loads((stereo_run / "run.json").read_text())["dataset"]
    again = tmp_path / "again"
    shutil.copytree(data, again)
    out = tmp_path / "stereo"
    args = ["evaluate", "stereo", "--run", str(stereo_run), "--mono-run", str(mono_run), "--mono-data", str(again)]
    assert main(args + ["--out", str(out)]) == 0
    md, data_out = _outputs(out, ["accuracy.png"])
    assert "--mono-data" in data_out["command"] and "the same stereo walks and test frames" in md
    assert {"GONet", "GONet+T"} <= {r["method"] for r in _rows(data_out, "Test split")}
    truth = np.load(again / "test" / "truth.npy")
    np.save(again / "test" / "truth.npy", 1 - truth)
    assert main(args + ["--out", str(tmp_path / "stereo2")]) == 2
    assert "not the same frames" in capsys.readouterr().err
    assert main(["evaluate", "stereo", "--run", str(stereo_run), "--mono-data", str(again), "--out", str(tmp_path / "s3")]) == 2
    assert "with --mono-run only" in capsys.readouterr().err


def test_figures_preprocess_the_walks_with_the_runs_view():
    from types import SimpleNamespace

    from walkaid.data.fisheye import Preprocessor, View, fisheye_for_camera
    from walkaid.data.walk import CameraModel
    from walkaid.evaluate.figures import corridor_walk, preprocess
    from walkaid.train.api import to_float

    frames, _, _ = corridor_walk("shadows", 1.0, 128, seed=0)
    run = lambda view: SimpleNamespace(ds=SimpleNamespace(image_size=32, meta={"view": view}),  # noqa: E731
                                       cfg=SimpleNamespace(model=SimpleNamespace(image_size=32)))
    narrow = preprocess(frames, run({"fov_deg": 70.0, "pitch_deg": 20.0}), stereo=False)
    whole = preprocess(frames, run(None), stereo=False)
    camera = CameraModel(cx_px=64, cy_px=64, radius_px=64)
    built = Preprocessor(fisheye_for_camera(camera, "mono"), (128, 128), size=32, view=View(70.0, 20.0)).to_uint8(frames[0])
    assert torch.equal(narrow[0], to_float(torch.from_numpy(built).permute(2, 0, 1).contiguous()))
    assert (narrow - whole).abs().mean() > 0.05


def test_figures_writes_pairs_saliency_and_time_series(mono_run, stereo_run, tmp_path):
    out = tmp_path / "fig"
    assert main(["evaluate", "figures", "--run", str(mono_run), "--stereo-run", str(stereo_run), "--walk-seconds", "4",
                 "--out", str(out)]) == 0
    md, data = _outputs(out, ["pairs.png", "saliency.png", "timeseries.png"])
    ts = data["timeseries"]
    assert set(ts) == {"glass_door", "shadows"}
    assert set(ts["glass_door"]) >= {"GONet", "GONet+T", "GONet+TS", "truth_traversable"}
    assert 0 in ts["glass_door"]["truth_traversable"] and set(ts["shadows"]["truth_traversable"]) == {1}
    rows = {(r["walk"], r["model"]): r["accuracy"] for r in _rows(data, "Time series")}
    assert rows[("shadows", "always traversable")] == rows[("glass_door", "the truth")] == 1.0
    assert rows[("glass_door", "always blocked")] == pytest.approx(1 - np.mean(ts["glass_door"]["truth_traversable"]))
    balanced = {(r["walk"], r["model"]): r["balanced_accuracy"] for r in _rows(data, "Time series")}

    def mean_recall(called: np.ndarray, free: np.ndarray) -> float:  # over the classes the walk holds
        return float(np.mean([c[m].mean() for c, m in ((called, free), (~called, ~free)) if m.any()]))

    for walk in ts:
        free = np.asarray(ts[walk]["truth_traversable"]) == 1
        for model, called in (("always traversable", np.ones_like(free)), ("always blocked", np.zeros_like(free)),
                              ("the truth", free), ("GONet", np.asarray(ts[walk]["GONet"]) >= 0.5)):
            assert balanced[(walk, model)] == pytest.approx(mean_recall(called, free)), (walk, model)
    assert balanced[("shadows", "always blocked")] == 0.0 and balanced[("glass_door", "the truth")] == 1.0
    assert set(data["saliency"]["mean"]) == {"left", "right"} and not data["unavailable"]


def test_real_tests_every_environment_once_on_models_that_never_saw_it(tmp_path):
    tree = make_image_tree(tmp_path / "tree", {"envA": (8, 6), "envB": (6, 8), "envC": (7, 5), "envD": (2, 9)})
    out = tmp_path / "real"
    assert main(["evaluate", "real", "--data", str(tree), "--folds", "2", "--gan-steps", "9", "--out", str(out)]) == 0
    md, data = _outputs(out, ["balanced_accuracy_per_env.png"])
    for fold in data["folds"]:  # a fixed budget, not a time box: 9 steps rounded up to whole epochs
        gan, invgen = fold["gonet"]["gan"], fold["gonet"]["invgen"]
        assert gan["stopped_by"] == "epochs" and 9 <= gan["steps"] < 9 + gan["steps"] / gan["epochs"]
        assert invgen["steps"] <= gan["steps"] and invgen["stopped_by"] in ("epochs", "patience")
    per_env = _rows(data, "Per test environment")
    assert sorted(r["env"] for r in per_env) == ["envA", "envB", "envC", "envD"]
    for fold in data["folds"]:
        assert not set(fold["test"]) & set(fold["train"]) and not set(fold["val"]) & set(fold["test"] + fold["train"])
    env_d = next(r for r in per_env if r["env"] == "envD")
    assert (env_d["free"], env_d["blocked"]) == (2, 9)
    pooled = {r["method"]: r for r in _rows(data, "All test")}
    assert {"GONet", "supervised CNN", "autoencoder"} <= set(pooled)
    for r in pooled.values():  # every method on all 51 test images, both classes present
        assert r["frames"] == 51 and r["balanced_accuracy"] == pytest.approx((r["positive_accuracy"] + r["negative_accuracy"]) / 2)


def test_real_with_a_step_budget_gives_the_same_figures_twice(tmp_path):
    """The benchmark is reproducible: the same command, run again, scores every image the same."""
    tree = make_image_tree(tmp_path / "tree", {"envA": (8, 6), "envB": (6, 8), "envC": (7, 5), "envD": (6, 6)})
    runs = []
    for name in ("first", "second"):
        assert main(["evaluate", "real", "--data", str(tree), "--folds", "2", "--gan-steps", "6",
                     "--out", str(tmp_path / name)]) == 0
        runs.append(json.loads((tmp_path / name / "results.json").read_text()))
    first, second = ({"pooled": d["pooled"], "per_env": _rows(d, "Per test environment"),
                      "all": _rows(d, "All test"), "steps": [f["gonet"]["gan"]["steps"] for f in d["folds"]]} for d in runs)
    assert first == second


def test_a_rerun_in_the_same_work_folder_reuses_the_trained_folds_and_gives_the_same_figures(tmp_path):
    """--work keeps each fold's training run: the same command again trains nothing, a stopped run
    resumes where it stopped, another budget or other training code retrains."""
    from walkaid.evaluate import real
    from walkaid.train.run import Run

    tree = make_image_tree(tmp_path / "tree", {"envA": (8, 6), "envB": (6, 8), "envC": (7, 5), "envD": (6, 6)})
    work = tmp_path / "work"

    def run(name, gan_steps=6):
        assert main(["evaluate", "real", "--data", str(tree), "--folds", "2", "--gan-steps", str(gan_steps), "--adapt",
                     "--steps", "2", "--work", str(work), "--out", str(tmp_path / name)]) == 0
        data = json.loads((tmp_path / name / "results.json").read_text())
        return data, [f["gonet"]["reused"] for f in data["folds"]]

    def written():  # every checkpoint and feature-cache file of the folds' training runs, and when it was written
        files = [*work.glob("fold*/run/checkpoints/*.ckpt"), *work.glob("fold*/run/cache/**/done.json")]
        return {f: f.stat().st_mtime_ns for f in files}

    def figures(d):  # every score and threshold; not the seconds the fine-tuning took
        scrub = lambda x: ({k: scrub(v) for k, v in x.items() if k != "elapsed_s"} if isinstance(x, dict) else x)  # noqa: E731
        return scrub({"pooled": d["pooled"], "per_env": d["per_environment"], "all": _rows(d, "All test")})

    first, reused = run("first")
    trained = written()
    assert reused == [False, False] and len([f for f in trained if f.name == "gan.ckpt"]) == 2
    assert any(f.name == "done.json" for f in trained) and any(f.name.startswith("classifier") for f in trained)
    again, reused = run("again")
    assert reused == [True, True] and written() == trained  # nothing trained or cached again
    assert figures(again) == figures(first)
    assert "trained by an earlier run in --work" in (tmp_path / "again" / "results.md").read_text()

    heads = sorted((work / "fold0" / "run" / "checkpoints").glob("classifier*.ckpt"))
    for f in heads:  # as if stopped before the heads were trained
        f.unlink()
    resumed, reused = run("resumed")
    now = written()
    assert reused == [True, True] and figures(resumed) == figures(first)
    assert all(now[f] == trained[f] for f in trained if f not in heads) and all(f in now for f in heads)

    other, reused = run("other", gan_steps=12)  # another budget: another config
    assert reused == [False, False] and all(written()[f] != now[f] for f in now if f.name == "gan.ckpt")
    assert all(f["gonet"]["gan"]["steps"] > g["gonet"]["gan"]["steps"] for f, g in zip(other["folds"], first["folds"]))
    run_dir = work / "fold0" / "run"
    info, cfg = json.loads((run_dir / "run.json").read_text()), Run.open(run_dir)[1]
    assert real.reusable_run(run_dir, info["data_fingerprint"], cfg)
    (run_dir / "run.json").write_text(json.dumps({**info, "training_code": "other code"}))
    assert not real.reusable_run(run_dir, info["data_fingerprint"], cfg)  # trained by other code: never reused
    (run_dir / "run.json").write_text("[]")  # not a run's record at all: retrained, no traceback
    assert run("broken", gan_steps=12)[1] == [False, True]


def test_a_fold_folder_is_emptied_all_but_its_run_and_a_link_in_it_is_removed_not_followed(tmp_path):
    from walkaid.evaluate.real import prepare_fold_dir, remove

    elsewhere = tmp_path / "elsewhere"
    (elsewhere / "sub").mkdir(parents=True)
    (elsewhere / "sub" / "keep.txt").write_text("not the suite's")
    fold = tmp_path / "fold0"
    (fold / "run").mkdir(parents=True)
    (fold / "run" / "run.json").write_text("{}")
    (fold / "data").mkdir()
    (fold / "val-adapt.pt").write_text("x")
    (fold / "linked").symlink_to(elsewhere)
    prepare_fold_dir(fold)
    assert sorted(c.name for c in fold.iterdir()) == ["run"] and (elsewhere / "sub" / "keep.txt").is_file()
    remove(fold / "run")
    assert not (fold / "run").exists()
    (fold / "run").write_text("a file where the run was")
    remove(fold / "run")
    remove(fold / "run")  # nothing there: nothing to do
    assert not (fold / "run").exists()


@pytest.mark.parametrize("flags, message", [
    (["--seed", "-1", "--out", "OUT"], "--seed must be 0 or more"),
    (["--out", "FILE/sub"], "a-file is a file"),  # said before any training, not after it
    (["--image-size", "1024", "--out", "OUT"], "--image-size must be a multiple of 16 from 32 to 512"),
    (["--width", "0", "--out", "OUT"], "--width must be 1 to 256, got 0"),  # not pydantic's traceback from the fold's config
])
def test_a_real_tree_with_bad_flags_is_refused_before_any_training(tmp_path, capsys, flags, message):
    tree = make_image_tree(tmp_path / "tree", {"a": (12, 12), "b": (12, 12), "c": (12, 12), "d": (12, 12)}, size=32)
    (tmp_path / "a-file").write_text("kept")
    flags = [str(tmp_path / "out") if f == "OUT" else str(tmp_path / "a-file" / "sub") if f == "FILE/sub" else f for f in flags]
    assert main(["evaluate", "real", "--data", str(tree), "--folds", "2", "--gan-steps", "1", *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "out").exists() and (tmp_path / "a-file").read_text() == "kept"


def test_an_environment_without_blocked_images_is_named_before_any_training(tmp_path, capsys):
    """Found by an audit: the import took it, a first fold trained for minutes, then the next fold's
    classifier failed on a scratch folder, never naming e3/blocked."""
    tree = make_image_tree(tmp_path / "tree", {"a": (12, 12), "b": (12, 12), "c": (12, 0)}, size=32)
    assert main(["evaluate", "real", "--data", str(tree), "--folds", "2", "--gan-steps", "1", "--work", str(tmp_path / "work"),
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{tree / 'c'}: no blocked/ images" in err[0], err
    assert not (tmp_path / "out").exists() and not list((tmp_path / "work").rglob("*.ckpt"))


def test_a_work_folder_walkaid_did_not_make_is_left_alone(tmp_path, capsys):
    """--work's folds are replaced on every run: only in a folder this suite made."""
    tree = make_image_tree(tmp_path / "tree", {"a": (12, 12), "b": (12, 12), "c": (12, 12), "d": (12, 12)}, size=32)
    work = tmp_path / "work"
    (work / "imported").mkdir(parents=True)
    (work / "imported" / "keep.txt").write_text("mine")
    assert main(["evaluate", "real", "--data", str(tree), "--folds", "2", "--gan-steps", "1", "--work", str(work),
                 "--out", str(tmp_path / "out")]) == 2
    assert "not empty, and not marked as this suite's" in capsys.readouterr().err
    assert (work / "imported" / "keep.txt").read_text() == "mine"


def test_make_folds_rejects_too_few_environments():
    from walkaid.evaluate.real import make_folds

    envs = {e: {"labels": np.array([1] * 12 + [0] * 12)} for e in "abcde"}
    folds = make_folds(envs, 2, seed=0)
    assert sorted(e for f in folds for e in f["test"]) == list("abcde")
    with pytest.raises(UserError):
        make_folds({e: envs[e] for e in "ab"}, 2, seed=0)
    with pytest.raises(UserError, match="between 2 and 5 for 5 environments"):
        make_folds(envs, 6, seed=0)
    one_out = make_folds(envs, 5, seed=0)  # leave one out: test 1, validation 1, train 3
    assert [len(f["test"]) for f in one_out] == [1] * 5 and all(len(f["train"]) == 3 for f in one_out)
    # 3 environments in 2 folds would test 2, validate 1 and train on none: the line names the k that works
    with pytest.raises(UserError, match="between 3 and 3 for 3 environments"):
        make_folds({e: envs[e] for e in "abc"}, 2, seed=0)
    assert all(f["train"] for f in make_folds({e: envs[e] for e in "abc"}, 3, seed=0))


@pytest.mark.parametrize("argv", [
    ["evaluate", "mono", "--out", "OUT"],  # no --run
    ["evaluate", "data-efficiency", "--run", "/nonexistent/run", "--out", "OUT"],
    ["evaluate", "real", "--data", "/nonexistent/tree", "--out", "OUT"],
    ["evaluate", "real", "--out", "OUT"],
    ["evaluate", "real", "--data", "/nonexistent/tree", "--gan-steps", "0", "--out", "OUT"],
    ["evaluate", "data-efficiency", "--run", "RUN", "--sizes", "ten", "--out", "OUT"],
    ["evaluate", "data-efficiency", "--run", "RUN", "--sizes", "10,,40", "--out", "OUT"],  # was read as 10,40
])
def test_bad_input_is_one_line_and_exit_2_and_writes_nothing(argv, tmp_path, capsys, mono_run):
    (tmp_path / "a-file").write_text("kept")
    argv = [str(tmp_path / "out") if a == "OUT" else str(mono_run) if a == "RUN" else a for a in argv]
    argv = [str(tmp_path / "a-file" / "sub") if a == "FILE/sub" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("walkaid: error:")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv, message", [
    (["warnings", "--seeds", "9001", "--steps", "5"], "--steps does not apply to evaluate warnings (it reads --model, --config, "),
    (["warnings", "--seeds", "9001", "--seed", "3"], "--seed does not apply to evaluate warnings"),
    (["warnings", "--seeds", "9001", "--work", "W"], "--work does not apply to evaluate warnings"),
    (["mono", "--run", "R", "--sizes", "1,2"], "--sizes does not apply to evaluate mono"),
    (["real", "--data", "D", "--steps", "400"], "--steps applies to evaluate real only with --adapt"),  # the default, given
    (["warnings", "--seeds", "9001", "--seed", "0"], "--seed does not apply to evaluate warnings"),
    (["real", "--data", "D", "--minutes", "nan"], "argument --minutes: must be a finite number, got 'nan'"),
])
def test_an_option_the_suite_does_not_read_is_refused_not_ignored(argv, message, tmp_path, capsys):
    """Until session 29 each of these ran the suite with the option silently ignored (nan: a pydantic traceback)."""
    try:
        code = main(["evaluate", *argv, "--out", str(tmp_path / "out")])
    except SystemExit as exit_:  # the parser's own refusal
        code = exit_.code
    assert code == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]
    assert not (tmp_path / "out").exists()


def test_out_is_new_empty_or_this_suites_results_never_another_folder(tmp_path, capsys):
    """Results are regenerated in place (docs/results/SUITE/), but a folder of something else is not written into."""
    from walkaid.evaluate.adapt_benchmark import FORMAT as ADAPT_FORMAT
    from walkaid.evaluate.commands import check_results_dir
    from walkaid.evaluate.tables import Report
    from walkaid.evaluate.warning_benchmark import FORMAT as WARNINGS_FORMAT

    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    argv = ["evaluate", "warnings", "--seeds", "9001", "--seconds", "1", "--out", str(out)]
    assert main(argv) == 2
    assert "not empty, and not the results of an earlier `walkaid evaluate warnings`" in capsys.readouterr().err
    (out / "results.json").write_text(json.dumps({"format": ADAPT_FORMAT}))  # another suite's
    assert main(argv) == 2
    assert "not the results of an earlier" in capsys.readouterr().err
    (out / "results.json").write_text(json.dumps({"format": WARNINGS_FORMAT}))
    assert main(argv) == 2  # accepted as this suite's folder: refused only further on, for its --seconds
    assert "--seconds must be" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "mine"
    # the suites written through Report name themselves
    Report("mono", tmp_path / "mono", "walkaid evaluate mono", "t").write()
    check_results_dir(str(tmp_path / "mono"), "mono")
    with pytest.raises(UserError, match="not the results of an earlier `walkaid evaluate figures`"):
        check_results_dir(str(tmp_path / "mono"), "figures")
    # a folder of someone's pictures is not taken for a stopped run's plots
    pictures = tmp_path / "pictures"
    pictures.mkdir()
    (pictures / "pairs.png").write_bytes(b"png")
    with pytest.raises(UserError, match="not the results of an earlier `walkaid evaluate figures`"):
        check_results_dir(str(pictures), "figures")


def test_a_folder_of_results_is_regenerated_by_its_own_command_only(tmp_path, capsys):
    """Found by an interruption audit: `evaluate warnings --seeds 9001` into the folder of a 9003-9005 run replaced
    its results without a word."""
    from walkaid.evaluate.commands import check_results_dir
    from walkaid.evaluate.warning_benchmark import FORMAT

    out = tmp_path / "ev"
    out.mkdir()
    theirs = f"walkaid evaluate warnings --seeds 9003-9005 --seconds 60.0 --camera-height 1.0 --out {out}"
    (out / "results.json").write_text(json.dumps({"format": FORMAT, "command": theirs}))
    check_results_dir(str(out), "warnings", theirs)
    check_results_dir(str(out), "warnings", theirs.replace(f"--out {out}", "--out elsewhere"))  # the folder given otherwise
    (out / "results.json").write_text(json.dumps({"format": FORMAT, "command": "walkaid 'unclosed"}))  # edited by hand
    with pytest.raises(UserError, match="holds the results of `walkaid 'unclosed`"):
        check_results_dir(str(out), "warnings", theirs)
    (out / "results.json").write_text(json.dumps({"format": FORMAT, "command": theirs}))
    with pytest.raises(UserError, match=r"holds the results of `walkaid evaluate warnings --seeds 9003-9005 .*`, which "
                                        r"this command would replace \(regenerating in place takes that command"):
        check_results_dir(str(out), "warnings", theirs.replace("9003-9005", "9001"))
    argv = ["evaluate", "warnings", "--seeds", "9001", "--seconds", "60", "--out", str(out)]
    assert main(argv) == 2 and "holds the results of" in capsys.readouterr().err


def test_a_stopped_suite_leaves_its_mark_and_goes_on_there_a_refused_one_leaves_nothing(tmp_path, capsys, monkeypatch):
    """--out is marked while a suite runs: a run stopped before its results.json may be given the same
    --out again (another suite's may not); a suite that refuses its input leaves no folder behind."""
    from walkaid.evaluate import commands
    from walkaid.cli import build_parser
    from walkaid.evaluate.commands import IN_PROGRESS, check_results_dir

    def stopped(*args, **kwargs):
        (tmp_path / "out" / "pairs.png").write_bytes(b"png")
        raise KeyboardInterrupt

    monkeypatch.setattr("walkaid.evaluate.figures.run_figures", stopped)
    argv = ["evaluate", "figures", "--run", str(tmp_path / "run"), "--out", str(tmp_path / "out")]
    with pytest.raises(KeyboardInterrupt, match=f"^interrupted; --out .* is marked unfinished \\({IN_PROGRESS}\\): the same command again"):
        commands._evaluate(build_parser().parse_args(argv))  # a bare Ctrl-C says "interrupted", not "" (found by a walk-through)
    command = (tmp_path / "out" / IN_PROGRESS).read_text().strip()  # the mark holds the command that stopped
    assert command.startswith("walkaid evaluate figures --run ") and command.endswith(f"--out {tmp_path / 'out'}")
    check_results_dir(str(tmp_path / "out"), "figures", command)
    with pytest.raises(UserError, match="not the results of an earlier `walkaid evaluate figures`"):  # another command
        check_results_dir(str(tmp_path / "out"), "figures", command.replace("--seed 0", "--seed 1"))
    with pytest.raises(UserError, match="not the results of an earlier `walkaid evaluate mono`"):
        check_results_dir(str(tmp_path / "out"), "mono", "walkaid evaluate mono --out x")
    (tmp_path / "out" / IN_PROGRESS).write_text("figures\n")  # an earlier walkaid's mark: the suite's name alone
    check_results_dir(str(tmp_path / "out"), "figures", command)
    (tmp_path / "marked").mkdir()  # a run that failed before writing anything: the folder is as good as empty
    (tmp_path / "marked" / IN_PROGRESS).write_text(command + "\n")
    check_results_dir(str(tmp_path / "marked"), "mono", "walkaid evaluate mono --out x")

    def finished(run, out, **kwargs):
        (tmp_path / "out" / "results.md").write_text("done")
        return tmp_path / "out" / "results.md"

    monkeypatch.setattr("walkaid.evaluate.figures.run_figures", finished)
    assert commands._evaluate(build_parser().parse_args(argv)) == 0
    assert sorted(f.name for f in (tmp_path / "out").iterdir()) == ["pairs.png", "results.md"]

    def refused(*args, **kwargs):
        raise UserError("--run: no such folder")

    monkeypatch.setattr("walkaid.evaluate.figures.run_figures", refused)
    argv[-1] = str(tmp_path / "new")
    assert main(argv) == 2
    assert "--run: no such folder" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()


def test_the_help_states_each_suite_options_default():
    """The parser's defaults are None (an option given is told from one left out): the help must say them."""
    import argparse

    from walkaid.cli import build_parser
    from walkaid.evaluate.commands import _DEFAULTS, _NOT_IN_COMMAND, _OPTIONS

    def subparsers(parser):
        return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices

    suites = subparsers(subparsers(build_parser())["evaluate"])
    assert set(suites) == set(SUITES)
    for suite, parser in suites.items():
        helps = {a.dest: a.help for a in parser._actions if a.help != argparse.SUPPRESS}
        assert set(helps) == {"help", "out", "threads", *_OPTIONS[suite], *_NOT_IN_COMMAND.get(suite, ())}, suite
        for name, default in _DEFAULTS.items():
            if name in helps and name != "sizes":  # "default: the paper's"
                assert (f"default {default:g}" if not isinstance(default, str) else f"default {default}") in helps[name], name


def test_options_before_the_suite_are_read_as_after_it(tmp_path, capsys):
    """Found by a review: one parser per suite refused `walkaid evaluate --out DIR warnings ...` ("invalid choice")."""
    for argv in (["--out", str(tmp_path / "o"), "warnings", "--seeds", "9001", "--seconds", "1"],
                 ["--seeds", "9001", "warnings", "--out", str(tmp_path / "o"), "--seconds", "1"],
                 ["warnings", "--seeds", "9001", "--seconds", "1", "--out", str(tmp_path / "o")]):
        assert main(["evaluate", *argv]) == 2
        assert capsys.readouterr().err.strip().splitlines() == ["walkaid: error: --seconds must be 10 to 3600, got 1"]
    assert main(["evaluate", "warnings", "--seeds", "9001"]) == 2
    assert "evaluate warnings needs --out DIR" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_each_suites_help_lists_its_own_options_only(capsys):
    """Found by a tester: `walkaid evaluate warnings --help` listed every suite's options, 38 of them."""
    with pytest.raises(SystemExit):
        main(["evaluate", "warnings", "--help"])
    shown = capsys.readouterr().out
    assert "--seeds" in shown and "--camera-height" in shown and "--folds" not in shown and "--resnet50" not in shown
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    shown = capsys.readouterr().out
    assert all(suite in shown for suite in SUITES) and "--seeds" not in shown


def test_a_seed_range_too_long_is_refused_before_it_is_built():
    """1-10**18 was built in full first: a MemoryError (1-10**9: minutes of swapping)."""
    from walkaid.evaluate.warning_benchmark import MAX_SEEDS, parse_seeds

    with pytest.raises(UserError, match=f"1 to {MAX_SEEDS} seeds"):
        parse_seeds(f"1-{10**18}")
    assert parse_seeds(f"1-{MAX_SEEDS}") == list(range(1, MAX_SEEDS + 1))


def test_mono_refuses_a_resnet_size_the_resnet_cannot_take_before_any_work(mono_run, tmp_path, capsys):
    """--resnet-size 0 was a traceback from F.interpolate at the ResNet row, after the latent search and baselines."""
    from walkaid.evaluate.resnet import ResNet

    torch.save(ResNet(50).state_dict(), tmp_path / "r50.pt")
    assert main(["evaluate", "mono", "--run", str(mono_run), "--resnet50", str(tmp_path / "r50.pt"), "--resnet-size", "0",
                 "--latent-steps", "1", "--latent-frames", "2", "--baseline-minutes", "0.01", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["walkaid: error: --resnet-size must be 32 to 1024 px, got 0"] and not (tmp_path / "out").exists()


def test_a_run_without_the_needed_stage_or_the_wrong_kind_is_a_user_error(mono_run, tmp_path, capsys):
    from tests.train.helpers import tiny_context

    import walkaid.train.run  # noqa: F401

    data = json.loads((mono_run / "run.json").read_text())["dataset"]
    tiny_context(tmp_path / "empty-run", data)  # config and run.json, no stage trained
    assert main(["evaluate", "mono", "--run", str(tmp_path / "empty-run"), "--out", str(tmp_path / "o1")]) == 2
    assert "stage gan is not complete" in capsys.readouterr().err
    assert main(["evaluate", "stereo", "--run", str(mono_run), "--out", str(tmp_path / "o2")]) == 2
    assert "needs a stereo dataset" in capsys.readouterr().err


def test_rgbd_dataset_puts_depth_in_a_fourth_channel_and_trains(tmp_path):
    from tests.train.helpers import make_dataset
    from walkaid.data.dataset import load_dataset
    from walkaid.errors import UserError
    from walkaid.evaluate.stereo import write_rgbd_dataset

    src = make_dataset(tmp_path / "mono", frames_per_walk=10)
    with pytest.raises(UserError, match="depth"):
        write_rgbd_dataset(src, tmp_path / "x")
    meta = json.loads((src / "dataset.json").read_text())
    for split in ("train", "val", "test"):
        n = len(np.load(src / split / "images.npy", mmap_mode="r"))
        np.save(src / split / "depth.npy", np.linspace(0, 16, n * 32 * 32).reshape(n, 32, 32).astype(np.float16))
        np.save(src / split / "hazard.npy", (np.arange(n) % 3 - 1).astype(np.int8))  # what blocks a frame, as build writes it
    # found by an audit: the hazard kinds were not copied, so the RGB-D dataset did not load and its row never trained
    (src / "dataset.json").write_text(json.dumps({**meta, "depth": True, "hazard_types": ["box", "pole"]}))
    ds = load_dataset(write_rgbd_dataset(src, tmp_path / "rgbd"))
    assert np.array_equal(ds.splits["val"].hazard, load_dataset(src).splits["val"].hazard)
    images, depth = ds.splits["train"].images, load_dataset(src).splits["train"].depth
    assert ds.channels == 4 and images.shape[-1] == 4
    assert np.array_equal(images[..., :3], load_dataset(src).splits["train"].images)
    expected = np.round(255 * np.clip(depth.astype(np.float32), 0, 8) / 8)
    assert np.abs(images[..., 3].astype(int) - expected).max() <= 1 and images[..., 3].max() == 255


def test_a_folder_of_the_tree_with_neither_class_is_named_not_dropped(tmp_path, capsys):
    """Found by a helper: an environment whose folders were named Free/ and Blocked/ (or nothing) was dropped
    by the import without a word, and the figures stood for fewer environments than were given."""
    tree = make_image_tree(tmp_path / "parent" / "tree", {"a": (12, 12), "b": (12, 12), "c": (12, 12)}, size=32)
    (tree / "c" / "free").rename(tree / "c" / "Free")
    (tree / "c" / "blocked").rename(tree / "c" / "Blocked")
    (tree / ".cache").mkdir()  # a hidden folder is no environment
    argv = ["evaluate", "real", "--folds", "2", "--gan-steps", "1", "--work", str(tmp_path / "work"), "--out", str(tmp_path / "out")]
    assert main([*argv, "--data", str(tree)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{tree / 'c'}: neither free/ nor blocked/ images (it holds Blocked/, Free/;" in err[0], err
    assert main([*argv, "--data", str(tmp_path / "parent")]) == 2  # the tree's parent: its one folder is the tree
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none of its 1 folders (tree) holds free/ and blocked/ images" in err[0], err
    assert not (tmp_path / "out").exists()
