"""walkaid evaluate adapt: a guided walk per building, adapted on its clear walking, scored before and after."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from walkaid.cli import main
from walkaid.evaluate.adapt_benchmark import ROWS, caregiver_excludes, kept_warnings, run_adapt_benchmark


@pytest.fixture(scope="module")
def tiny_fp32(tmp_path_factory):
    """An untrained 32 px GONet+T exported as float32 with its checkpoint beside it (adapt fine-tunes that)."""
    from walkaid.checkpoint import save_checkpoint
    from walkaid.export.frames import generated_frames
    from walkaid.export.script import export_model
    from walkaid.export.untrained import untrained_nets

    torch.set_num_threads(1)
    nets = untrained_nets(image_size=32, width=8, seed=0)
    folder = tmp_path_factory.mktemp("model")
    save_checkpoint(folder / "tiny.ckpt", stage="gonet-t", nets={k: (k, v) for k, v in nets.items()}, step=0, epoch=0,
                    complete=True, invgen_lambda=0.1)
    export_model(nets, folder / "tiny.fp32.pt", generated_frames(nets["gen"], calibration=4, verification=4),
                 precision="fp32", meta={"untrained": True})
    return folder / "tiny.fp32.pt"


def test_the_caregiver_excludes_every_blocked_stretch_padded_and_merged():
    t = np.arange(12) / 2.0  # 0.0 .. 5.5 s
    traversable = np.array([1, 1, 0, 0, 1, 1, 1, 1, 1, 0, 1, 1])
    assert caregiver_excludes(t, traversable, pad_s=0.5) == [(0.5, 2.0), (4.0, 5.0)]
    assert caregiver_excludes(t, traversable, pad_s=1.5) == [(0.0, 6.0)]  # padding joins the two
    assert caregiver_excludes(t, np.ones(12), pad_s=1.0) == []


def test_kept_warnings_allows_one_fewer_and_a_refused_building_is_not_counted():
    from walkaid.evaluate.adapt_benchmark import kept_line

    b = lambda before, after, refused=None: {"before": {"hazards_warned": before}, "after": {"hazards_warned": after},  # noqa: E731
                                             "refused": refused}
    assert kept_warnings(b(5, 5)) and kept_warnings(b(5, 4)) and kept_warnings(b(2, 7))
    assert not kept_warnings(b(5, 3))
    # found by an audit: a refused adaptation, scored as before, counted as keeping its warnings
    line = kept_line([b(5, 5), b(5, 3), b(1, 1), b(4, 4, "too little clear walking")])
    assert line.startswith("Buildings that warn of at least as many hazards after as before, within one: **2 of 3 adapted** "
                           "(1 refused, not counted: scored as before)")
    assert "never UNSAFE after adapting would keep 1 of them, always UNSAFE all 3" in line  # the floors beside it


def test_one_building_end_to_end_before_and_after_with_the_floors(tmp_path, tiny_fp32):
    from walkaid.train.adapt import AdaptSettings

    out = tmp_path / "adapt"
    settings = AdaptSettings(steps=2, min_positives=5, max_excluded_fraction=1.0)
    run_adapt_benchmark(str(tiny_fp32), out, command="test", seeds=[9005], guided_s=60, walk_duration_s=30, settings=settings)
    results = json.loads((out / "results.json").read_text())
    (b,) = results["per_building"]
    assert b["seed"] == 9005 and b["refused"] is None and b["train_frames"] >= 5
    assert set(ROWS) <= set(results["pooled"]) and set(ROWS) <= set(b)
    assert results["pooled"]["oracle"]["per_frame"]["balanced_accuracy"] == 1.0
    assert results["pooled"]["always_unsafe"]["clear_time_unsafe_fraction"] == 1.0
    assert results["pooled"]["never_unsafe"]["hazards_warned"] == 0
    guided = b["guided_walk"]
    assert "w509005" in guided and "9005-300s" not in guided  # another walk than the one scored
    text = (out / "results.md").read_text()
    assert "model after adapting" in text and "oracle (truth as p)" in text and "kept warnings" in text
    # the output calibration is reported per building: fitted (logit x a + b) or why not
    c = b["output_calibration"]
    assert {"scale", "shift", "clear_frames", "excluded_frames"} <= set(c)
    assert (f"x {c['scale']:.2f} {c['shift']:+.2f}" in text) if "skipped" not in c else (c["skipped"] in text)
    # and whether the shift was bounded to keep the guided walk's warnings
    k = b["caregiver_warnings"]
    assert {"stretches", "warned", "max_offset", "offset_for_target"} <= set(k) and 0 <= k["warned"] <= k["stretches"]
    assert f"| {k['warned']} of {k['stretches']} |" in text
    assert b["logit_offset"] <= k["offset_for_target"] and (k["max_offset"] is None or b["logit_offset"] <= k["max_offset"])
    # The adapted model is cached: a second run scores again without adapting again.
    models = sorted((tmp_path / "cache" / "adapt" / "models").glob("*.fp32.pt"))
    assert len(models) == 1
    # "after" is the adapted file's own score (found by an audit: after = before passed every test)
    from walkaid.evaluate.warning_benchmark import WalkSpec, score_walk

    assert b["scored_model_files"] == {"before": str(tiny_fp32), "after": str(models[0])}
    adapted_row = score_walk((WalkSpec(9005, 30, 1.0), str(models[0]), None))["model"]
    assert all(b["after"][k] == pytest.approx(adapted_row[k], abs=1e-4) for k in b["after"] if adapted_row[k] is not None)
    # a caregiver has no simulator truth: the guided walk's truth.csv leaves nothing out, the excludes do
    from walkaid.modelfile import read_metadata

    adapted = read_metadata(models[0])["adapted"]
    assert adapted["spans_files"] == [] and adapted["excluded_by_spans_frames"] == 0 and adapted["exclude_s"]
    mtime = models[0].stat().st_mtime_ns
    run_adapt_benchmark(str(tiny_fp32), out, command="test", seeds=[9005], guided_s=60, walk_duration_s=30, settings=settings)
    assert models[0].stat().st_mtime_ns == mtime


def test_a_model_adapted_by_other_code_is_adapted_again(tmp_path, tiny_fp32, monkeypatch):
    """Found in session 25: after adapt's false-alarm count changed, the benchmark reused every cached
    model the old code had adapted, and wrote the old figures in seconds."""
    from walkaid.evaluate import runs
    from walkaid.train.adapt import AdaptSettings

    settings = AdaptSettings(steps=1, min_positives=5, max_excluded_fraction=1.0)
    args = dict(command="test", seeds=[9005], guided_s=60, walk_duration_s=30, settings=settings)
    run_adapt_benchmark(str(tiny_fp32), tmp_path / "a", **args)
    monkeypatch.setattr(runs, "code_hash", lambda parts, skip=(): "other code")
    run_adapt_benchmark(str(tiny_fp32), tmp_path / "b", **args)
    assert len(list((tmp_path / "cache" / "adapt" / "models").glob("*.fp32.pt"))) == 2


def test_a_model_adapted_on_other_excludes_is_adapted_again(tmp_path, tiny_fp32, monkeypatch):
    """Found by a review: the excludes (made in this module, which the code hash leaves out) were not in the
    cached model's name, so a wider padding reused every model adapted with the narrower one."""
    from walkaid.evaluate import adapt_benchmark
    from walkaid.train.adapt import AdaptSettings

    settings = AdaptSettings(steps=1, min_positives=5, max_excluded_fraction=1.0)
    args = dict(command="test", seeds=[9005], guided_s=60, walk_duration_s=30, settings=settings)
    run_adapt_benchmark(str(tiny_fp32), tmp_path / "a", **args)
    padded = adapt_benchmark.caregiver_excludes
    monkeypatch.setattr(adapt_benchmark, "caregiver_excludes", lambda t_s, traversable: padded(t_s, traversable, pad_s=2.0))
    run_adapt_benchmark(str(tiny_fp32), tmp_path / "b", **args)
    assert len(list((tmp_path / "cache" / "adapt" / "models").glob("*.fp32.pt"))) == 2
    (a,), (b,) = (json.loads((tmp_path / d / "results.json").read_text())["per_building"] for d in "ab")
    assert a["excluded_s"] != b["excluded_s"]


def test_buildings_adapted_in_parallel_give_the_same_results(tmp_path, tiny_fp32, monkeypatch):
    from walkaid.train.adapt import AdaptSettings

    settings = AdaptSettings(steps=2, min_positives=5, max_excluded_fraction=1.0)
    for jobs in (1, 2):
        monkeypatch.setenv("WALKAID_CACHE", str(tmp_path / f"cache{jobs}"))  # each simulates and adapts afresh
        run_adapt_benchmark(str(tiny_fp32), tmp_path / f"o{jobs}", command="test", seeds=[9005, 9006], guided_s=60,
                            walk_duration_s=30, settings=settings, jobs=jobs)
    one, two = (json.loads((tmp_path / f"o{jobs}" / "results.json").read_text()) for jobs in (1, 2))
    assert [b["seed"] for b in two["per_building"]] == [9005, 9006]
    same = lambda b: {k: v for k, v in b.items() if k not in ("guided_walk", "scored_model_files", "fine_tune_s")}  # noqa: E731  (its cache, its clock)
    assert [same(b) for b in one["per_building"]] == [same(b) for b in two["per_building"]]
    assert one["pooled"] == two["pooled"]


def test_a_guided_walk_with_too_little_to_learn_is_reported_not_fatal(tmp_path, tiny_fp32):
    from walkaid.train.adapt import AdaptSettings

    settings = AdaptSettings(steps=2, min_positives=100000, max_excluded_fraction=1.0)
    run_adapt_benchmark(str(tiny_fp32), tmp_path / "o", command="test", seeds=[9005], guided_s=60, walk_duration_s=30, settings=settings)
    (b,) = json.loads((tmp_path / "o" / "results.json").read_text())["per_building"]
    assert "adaptation needs at least 100000" in b["refused"]
    assert b["after"] == b["before"]
    # walked again, once, twice as long, as the refusal tells a caregiver; refused again, both are named
    assert [r["guided_s"] for r in b["refused_walks"]] == [60, 120]
    assert b["refused"].startswith("60 s walk: ") and "; 120 s walk: " in b["refused"]
    assert "0 adapted** (1 refused, not counted" in (tmp_path / "o" / "results.md").read_text()


def test_a_refused_guided_walk_is_walked_again_twice_as_long_and_adapted_on(tmp_path, tiny_fp32):
    import re

    from walkaid.train.adapt import AdaptSettings

    args = dict(command="test", seeds=[9005], guided_s=60, walk_duration_s=30)
    run_adapt_benchmark(str(tiny_fp32), tmp_path / "probe", **args,
                        settings=AdaptSettings(steps=2, min_positives=100000, max_excluded_fraction=1.0))
    (probe,) = json.loads((tmp_path / "probe" / "results.json").read_text())["per_building"]
    learnt = [int(re.search(r"(\d+) frames to learn from", r["refused"]).group(1)) for r in probe["refused_walks"]]
    assert learnt[1] > learnt[0]  # the longer walk walks on from the same start: more clear walking
    # a minimum the 60 s walk misses and the 120 s one meets
    run_adapt_benchmark(str(tiny_fp32), tmp_path / "o", **args,
                        settings=AdaptSettings(steps=2, min_positives=learnt[0] + 1, max_excluded_fraction=1.0))
    results = json.loads((tmp_path / "o" / "results.json").read_text())
    (b,) = results["per_building"]
    assert b["refused"] is None and b["guided_s"] == 120 and b["train_frames"] == learnt[1]
    assert [r["guided_s"] for r in b["refused_walks"]] == [60] and "-120s-" in b["guided_walk"]
    assert b["scored_model_files"]["after"] != b["scored_model_files"]["before"]  # the adapted model was scored
    assert results["guided_retry_factor"] == 2
    text = (tmp_path / "o" / "results.md").read_text()
    assert "**1 of 1 adapted** (1 of them on a guided walk walked again)" in text
    assert "Walked again (adapted on the longer walk):\n- 9005: the 60 s walk was refused: " in text
    assert f"| 9005 | 120 | {learnt[1]} |" in text


def test_a_walk_is_walked_again_at_most_to_the_longest_guided_walk():
    from walkaid.evaluate.adapt_benchmark import MAX_GUIDED_S, guided_lengths_s

    assert guided_lengths_s(180.0) == [180.0, 360.0]
    assert guided_lengths_s(1000.0) == [1000.0, MAX_GUIDED_S] and guided_lengths_s(MAX_GUIDED_S) == [MAX_GUIDED_S]


def test_a_model_adapt_cannot_fine_tune_is_refused_before_any_simulation(tmp_path, tiny_fp32):
    """Found by a review: a model file without its checkpoint was found out only in each worker, after each had
    simulated its building's guided walk."""
    import shutil

    from walkaid.errors import UserError
    from walkaid.train.adapt import AdaptSettings

    alone = tmp_path / "alone" / "tiny.fp32.pt"  # the model file without the checkpoint adapt fine-tunes
    alone.parent.mkdir()
    shutil.copy(tiny_fp32, alone)
    with pytest.raises(UserError, match="its checkpoint .* is missing"):
        run_adapt_benchmark(str(alone), tmp_path / "o", command="test", seeds=[9005], guided_s=60, walk_duration_s=30,
                            settings=AdaptSettings(steps=2, min_positives=5, max_excluded_fraction=1.0))
    assert not list((tmp_path / "cache" / "adapt").glob("guided-*")) and not (tmp_path / "o").exists()


def test_an_error_other_than_too_little_to_learn_stops_the_run_and_is_not_kept_as_a_refusal(tmp_path, tiny_fp32,
                                                                                            monkeypatch):
    """Found by a review: every error of adapt (a model without its checkpoint, a full disk) was kept in the cache as
    this building's refusal, for good, and a walk twice as long was simulated and refused for it too."""
    from walkaid.errors import UserError
    from walkaid.train import adapt_commands
    from walkaid.train.adapt import AdaptSettings

    def disk_full(*args, **kwargs):
        raise UserError("--out: no room left on the disk")

    monkeypatch.setattr(adapt_commands, "adapt_model", disk_full)
    with pytest.raises(UserError, match="no room left"):
        run_adapt_benchmark(str(tiny_fp32), tmp_path / "o", command="test", seeds=[9005], guided_s=60, walk_duration_s=30,
                            settings=AdaptSettings(steps=2, min_positives=5, max_excluded_fraction=1.0))
    cache = tmp_path / "cache" / "adapt"
    assert list(cache.glob("guided-9005-*-60s-*")) and not list(cache.glob("guided-9005-*-120s-*"))
    assert not list((cache / "models").glob("*.json")) and not (tmp_path / "o").exists()


@pytest.mark.parametrize("extra, words", [
    ([], "--seeds"),
    (["--seeds", "9001", "--guided-seconds", "5"], "--guided-seconds"),
    (["--seeds", "9001", "--steps", "0"], "--steps"),
    (["--seeds", "9001", "--steps", "400,800"], "--steps must be one count"),
    (["--seeds", "9001", "--jobs", "0"], "--jobs must be at least 1"),
    (["--seeds", "9001", "--model", "/nonexistent.pt"], "nonexistent"),
    (["--seeds", "9001", "--camera-height", "5"], "--camera-height must be 0.2 to 2.0 m"),
    (["--seeds", "9001", "--seconds", "5"], "--seconds must be 10 to 3600"),
    (["--seeds", "9001", "--config", "CONFIG"], "unknown key"),  # now, not in each building's worker (nor cached)
    (["--seeds", "9001", "--seed", "-1"], "--seed does not apply to evaluate adapt"),  # its seeds are --seeds
    (["--seeds", "9001", "--config", "MODELCFG"], "/nowhere/home.fp32.pt"),  # no --model: the config's (was a TypeError)
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, extra, words):
    (tmp_path / "bad.yaml").write_text("hysteresis:\n  no_such_key: 1\n")
    (tmp_path / "model.yaml").write_text("model:\n  path: /nowhere/home.fp32.pt\n")
    extra = [str(tmp_path / "bad.yaml") if a == "CONFIG" else str(tmp_path / "model.yaml") if a == "MODELCFG" else a
             for a in extra]
    assert main(["evaluate", "adapt", "--out", str(tmp_path / "o"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0]
    assert not (tmp_path / "o").exists()
    assert not (tmp_path / "cache").exists()  # nothing simulated, adapted or cached


def test_a_config_error_crosses_from_a_worker_process_intact():
    import pickle

    from walkaid.configbase import ConfigError

    error = pickle.loads(pickle.dumps(ConfigError("c.yaml", ["c.yaml: hysteresis.x: unknown key", "c.yaml: rate: bad"])))
    assert isinstance(error, ConfigError) and error.source == "c.yaml" and len(error.problems) == 2

