"""Each stage on tiny data: the loss falls, checkpoints round-trip, resume = uninterrupted, seeded = repeatable."""

import json

import numpy as np
import pytest
import torch

from walkaid.checkpoint import load_checkpoint, load_nets
from walkaid.train.loop import Interrupted

from .helpers import interrupting_run, read_log, same_weights, tiny_context

GAN = {"gan": {"epochs": 10}}  # 96 positives / 16 = 6 steps per epoch


def _mean(rows, key):
    return float(np.mean([float(r[key]) for r in rows]))


@pytest.fixture(scope="module")
def gan_run(tiny_data, tmp_path_factory):
    """One uninterrupted GAN run, shared by the GAN tests and the later stages."""
    from walkaid.train.gan import train_gan

    ctx = tiny_context(tmp_path_factory.mktemp("gan") / "run", tiny_data, GAN)
    train_gan(ctx)
    return ctx


def test_gan_generator_moves_towards_the_positives_and_a_grid_is_written_per_epoch(gan_run):
    # GAN losses oscillate by design; what must improve is how much generated views look like real ones
    from walkaid.nets import Gen, init_dcgan_weights
    from walkaid.train.data import load_images, to_float
    from walkaid.train.gan import gan_config, load_gan, positive_indices

    rows = read_log(gan_run.run.path / "logs" / "gan.csv")
    assert len(rows) == 60 and all(np.isfinite(float(r["loss_d"])) for r in rows)
    real = to_float(load_images(gan_run.ds.splits["train"], positive_indices(gan_run), 32)).mean(0)
    z = torch.randn(64, 16, generator=torch.Generator().manual_seed(1))
    torch.manual_seed(0)
    untrained = Gen(gan_config(gan_run))
    untrained.apply(init_dcgan_weights)
    trained, _ = load_gan(gan_run)
    with torch.no_grad():
        before = (untrained.eval()(z).mean(0) - real).abs().mean()
        after = (trained(z).mean(0) - real).abs().mean()
    assert after < 0.7 * before
    assert sorted(p.name for p in (gan_run.run.path / "samples").glob("gan-*.png")) == [f"gan-epoch{e:03d}.png" for e in range(10)]


def test_gan_checkpoint_round_trips_with_everything_resume_needs(gan_run):
    payload = load_checkpoint(gan_run.run.checkpoint("gan"))
    assert payload["complete"] and payload["step"] == 60 and payload["epoch"] == 10
    assert payload["data_fingerprint"] == gan_run.ds.fingerprint
    assert "view" in payload and payload["view"] is None  # the whole lens, said (an export need not guess)
    assert payload["train_config"]["model"]["width"] == 8
    assert {"gen", "dis"} <= set(payload["optimizers"]) and "torch" in payload["rng"]
    nets = load_nets(gan_run.run.checkpoint("gan"))
    assert same_weights(nets["gen"].state_dict(), payload["nets"]["gen"]["state_dict"])
    z = torch.randn(2, 16)
    assert nets["gen"](z).shape == (2, 3, 32, 32)


def test_checkpoints_record_the_view_their_dataset_shows(tiny_data, tmp_path):
    import json
    import shutil

    narrowed = tmp_path / "data"
    shutil.copytree(tiny_data, narrowed)
    meta = json.loads((narrowed / "dataset.json").read_text())
    (narrowed / "dataset.json").write_text(json.dumps({**meta, "view": {"fov_deg": 70.0, "pitch_deg": 20.0}}))
    extra = tiny_context(tmp_path / "run", narrowed).checkpoint_extra(step=3)
    assert extra["view"] == {"fov_deg": 70.0, "pitch_deg": 20.0} and extra["step"] == 3


def test_gan_resumed_after_an_interruption_equals_the_uninterrupted_run(gan_run, tiny_data, tmp_path):
    from walkaid.train.gan import train_gan

    ctx = tiny_context(tmp_path / "run", tiny_data, GAN, run_class=interrupting_run(27))
    with pytest.raises(Interrupted):
        train_gan(ctx)
    stopped = load_checkpoint(ctx.run.checkpoint("gan"))
    assert (stopped["step"], stopped["epoch"], stopped["batch"], stopped["complete"]) == (27, 4, 3, False)
    from walkaid.train.loop import STOP

    STOP.requested = False
    resumed = tiny_context(tmp_path / "run", tiny_data, GAN)
    summary = train_gan(resumed)
    assert summary["steps"] == 60
    a, b = load_checkpoint(gan_run.run.checkpoint("gan")), load_checkpoint(resumed.run.checkpoint("gan"))
    for net in ("gen", "dis"):
        assert same_weights(a["nets"][net]["state_dict"], b["nets"][net]["state_dict"])
    assert [r["step"] for r in read_log(resumed.run.path / "logs" / "gan.csv")] == [str(s) for s in range(1, 61)]


def test_two_seeded_gan_runs_give_the_same_weights_and_another_seed_does_not(tiny_data, tmp_path):
    from walkaid.train.gan import train_gan

    weights = []
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        ctx = tiny_context(tmp_path / name, tiny_data, {"seed": seed, "gan": {"epochs": 1}})
        train_gan(ctx)
        weights.append(load_checkpoint(ctx.run.checkpoint("gan"))["nets"]["gen"]["state_dict"])
    assert same_weights(weights[0], weights[1])
    assert not same_weights(weights[0], weights[2])


def test_invgen_loss_falls_and_resume_equals_uninterrupted(gan_run, tmp_path):
    import shutil

    from walkaid.train.gan import load_gan
    from walkaid.train.invgen import fit_invgen
    from walkaid.train.loop import STOP

    from walkaid.nets import InvGen, init_dcgan_weights
    from walkaid.train.gan import gan_config
    from walkaid.train.invgen import validation_metrics

    gen, dis = load_gan(gan_run)
    full = fit_invgen(gan_run, "invgen-test", 0.1, 4, None, gen, dis)
    rows = read_log(gan_run.run.path / "logs" / "invgen-test.csv")
    assert full["steps"] == len(rows) == 24
    # training batches are augmented (noisy losses): judge on the clean validation positives
    torch.manual_seed(0)
    untrained = InvGen(gan_config(gan_run)).apply(init_dcgan_weights)
    assert full["val_pixel_l1"] < 0.85 * validation_metrics(gan_run, untrained, gen, dis)["val_pixel_l1"]
    assert {"val_pixel_l1", "auc_R", "auc_D", "score"} <= set(full)

    shutil.copytree(gan_run.run.path, tmp_path / "run")
    (tmp_path / "run" / "checkpoints" / "invgen-test.ckpt").unlink()
    (tmp_path / "run" / "logs" / "invgen-test.csv").unlink()  # the full run's
    ctx = tiny_context(tmp_path / "run", gan_run.ds.path, GAN, run_class=interrupting_run(14))
    with pytest.raises(Interrupted):
        fit_invgen(ctx, "invgen-test", 0.1, 4, None, gen, dis)
    assert load_checkpoint(ctx.run.checkpoint("invgen-test"))["step"] == 14
    STOP.requested = False
    ctx = tiny_context(tmp_path / "run", gan_run.ds.path, GAN)
    fit_invgen(ctx, "invgen-test", 0.1, 4, None, gen, dis)
    a = load_checkpoint(gan_run.run.checkpoint("invgen-test"))["nets"]["invgen"]["state_dict"]
    b = load_checkpoint(ctx.run.checkpoint("invgen-test"))["nets"]["invgen"]["state_dict"]
    assert same_weights(a, b)
    # resumed from step 14, not run again from 0 (found by an audit: a seeded restart gives the same weights)
    assert [r["step"] for r in read_log(ctx.run.path / "logs" / "invgen-test.csv")] == [str(s) for s in range(1, 25)]


@pytest.fixture(scope="module")
def heads_run(gan_run):
    """InvGen, the classifier ablations and re-annotation on top of the shared GAN run."""
    from walkaid.train.classifier import train_classifier
    from walkaid.train.invgen import train_invgen
    from walkaid.train.reannotate import reannotate

    train_invgen(gan_run)
    train_classifier(gan_run)
    reannotate(gan_run)
    return gan_run


def test_invgen_sweep_is_written_and_the_best_lambda_trained(heads_run):
    sweep = (heads_run.run.path / "invgen_sweep.csv").read_text().splitlines()
    assert sweep[0].startswith("lambda,") and len(sweep) == 1 + len(heads_run.cfg.invgen.lambdas)
    chosen = load_checkpoint(heads_run.run.checkpoint("invgen"))
    scores = {float(line.split(",")[0]): float(line.split(",")[-1]) for line in sweep[1:]}
    assert chosen["invgen_lambda"] == max(scores, key=scores.get)


def test_every_ablation_is_reported_and_beats_chance(heads_run):
    from walkaid.nets import FEATURE_SETS

    report = heads_run.run.read_json("classifier.json")
    assert list(report["ablations"]) == list(FEATURE_SETS)
    for r in report["ablations"].values():
        assert {"val_accuracy", "test_accuracy", "best_epoch", "val_loss"} <= set(r) and r["test_accuracy"] is not None
    # the synthetic obstacles change the pixels: the residual alone must separate them
    assert report["ablations"]["R"]["test_accuracy"] > 0.8
    assert "| R+D+F |" in (heads_run.run.path / "classifier.md").read_text()


def test_classifier_resumes_per_ablation_with_the_same_heads(heads_run, tmp_path):
    import shutil

    from walkaid.train.classifier import train_classifier

    shutil.copytree(heads_run.run.path, tmp_path / "run")
    for name in ("classifier", "classifier-RDF", "classifier-RF"):
        (tmp_path / "run" / "checkpoints" / f"{name}.ckpt").unlink()
    ctx = tiny_context(tmp_path / "run", heads_run.ds.path, GAN)
    train_classifier(ctx)
    for name in ("classifier-RDF", "classifier-RF", "classifier"):
        a = load_checkpoint(heads_run.run.checkpoint(name))["nets"]["classifier"]["state_dict"]
        b = load_checkpoint(ctx.run.checkpoint(name))["nets"]["classifier"]["state_dict"]
        assert same_weights(a, b)


def test_ctrl_c_in_the_classifier_stage_stops_it_keeping_the_heads_finished(heads_run, tmp_path, monkeypatch):
    """Found by a helper: the first Ctrl-C was ignored through every head of the classifier stage (and then named
    the temporal stage as where it stopped)."""
    import shutil

    from walkaid.train import classifier
    from walkaid.train.loop import STOP
    from walkaid.train.pipeline import run_stages

    shutil.copytree(heads_run.run.path, tmp_path / "run")
    for name in ("classifier", "classifier-RDF", "classifier-RF"):
        (tmp_path / "run" / "checkpoints" / f"{name}.ckpt").unlink()
    real = classifier.predict
    calls = []

    def stop_in_rdf(head, store, idx, device):  # the stop comes while the R+D+F head trains
        calls.append(head.keys)
        if len(calls) == 1:
            STOP.requested, STOP.signal_name = True, "SIGINT"
        return real(head, store, idx, device)

    monkeypatch.setattr(classifier, "predict", stop_in_rdf)
    try:
        with pytest.raises(Interrupted, match=r"classifier R\+F: epoch 1: stopped by SIGINT; the heads finished before it"):
            classifier.train_classifier(tiny_context(tmp_path / "run", heads_run.ds.path, GAN))
        STOP.requested = True
        with pytest.raises(Interrupted, match="before gan: stopped by SIGINT"):  # between stages too
            run_stages(tiny_context(tmp_path / "run", heads_run.ds.path, GAN), "all")
    finally:
        STOP.requested, STOP.signal_name = False, ""
    assert not (tmp_path / "run" / "checkpoints" / "classifier-RF.ckpt").exists()


def test_ctrl_c_while_the_feature_cache_is_computed_stops_it_and_a_resume_computes_it_again(heads_run, tmp_path):
    """Found by an interruption audit: a stop waited for every feature store to be computed (4-5 minutes at the cpu
    preset), then for a classifier epoch."""
    import shutil

    from walkaid.train.features import run_feature_stores
    from walkaid.train.loop import STOP

    shutil.copytree(heads_run.run.path, tmp_path / "run", ignore=shutil.ignore_patterns("cache"))
    ctx = tiny_context(tmp_path / "run", heads_run.ds.path, GAN)
    try:
        STOP.requested, STOP.signal_name = True, "SIGTERM"
        with pytest.raises(Interrupted, match="features train: stopped by SIGTERM; the stores already computed are kept") as stop:
            run_feature_stores(ctx)
        assert stop.value.exit_code == 143
    finally:
        STOP.requested, STOP.signal_name = False, ""
    assert not (tmp_path / "run" / "cache" / "features-train" / "done.json").exists()  # not taken as complete
    stores = run_feature_stores(ctx)
    for name in ("train", "val"):
        ours, theirs = (np.load(root / "cache" / f"features-{name}" / "R.npy") for root in (tmp_path / "run", heads_run.run.path))
        assert np.array_equal(ours, theirs) and len(stores[name]) == len(theirs)


def test_fit_head_lowers_the_validation_loss_from_its_initial_value(heads_run):
    from walkaid.nets import ClassifierHead
    from walkaid.train.classifier import eval_frames, fit_head, head_config, labelled_train_set, predict
    from walkaid.train.features import FeatureStore, train_stores

    names = ("train", "val", "train-aug1")
    stores = {s: FeatureStore(heads_run.run.path / "cache" / f"features-{s}") for s in names}
    idx, y = labelled_train_set(heads_run)
    vi, vy = eval_frames(heads_run.ds.splits["val"])
    torch.manual_seed(0)
    untrained = ClassifierHead(head_config(heads_run, "R+D+F"))
    before = float(np.mean((predict(untrained, stores["val"], vi, "cpu") - vy) ** 2))
    _, info = fit_head(heads_run, "R+D+F", train_stores(heads_run, stores), idx, y, stores["val"], vi, vy, epochs=20,
                       patience=5, lr=3e-3, batch_size=16, seed=0, balance=True)
    assert info["val_loss"] < 0.5 * before


def test_reannotation_keeps_known_labels_and_reports_epsilon(heads_run):
    payload = load_checkpoint(heads_run.run.checkpoint("reannotate"))
    targets, train = payload["targets"].numpy(), heads_run.ds.splits["train"]
    hand = train.hand_label >= 0
    assert np.array_equal(targets[hand], train.hand_label[hand])
    assert np.all(targets[train.auto_positive & ~hand] == 1)
    u = train.unlabelled
    assert len(u) and np.all((targets[u] >= 0) & (targets[u] <= 1)) and len(np.unique(targets[u])) > 1
    summary = payload["summary"]
    assert summary["unlabelled_frames"] == len(u) and 0 <= summary["epsilon"] < 0.5


@pytest.mark.parametrize("carry_state", [True, False], ids=["whole-walks-state-carried", "paper-sequences"])
def test_temporal_loss_falls_and_resume_equals_uninterrupted(heads_run, tmp_path, carry_state):
    import shutil

    from walkaid.train.loop import STOP
    from walkaid.train.temporal import train_temporal

    over = {**GAN, "temporal": {"epochs": 3, "patience": 10, "carry_state": carry_state}}
    shutil.copytree(heads_run.run.path, tmp_path / "full")
    shutil.copytree(heads_run.run.path, tmp_path / "cut")
    full = tiny_context(tmp_path / "full", heads_run.ds.path, over)
    summary = train_temporal(full)
    rows = read_log(full.run.path / "logs" / "temporal.csv")
    per_epoch = len(rows) // 3
    assert _mean(rows[-per_epoch:], "loss") < _mean(rows[:per_epoch], "loss")
    assert summary["variant"] == "GONet+T" and summary["carry_state"] is carry_state

    ctx = tiny_context(tmp_path / "cut", heads_run.ds.path, over, run_class=interrupting_run(per_epoch + 2))
    with pytest.raises(Interrupted):
        train_temporal(ctx)
    STOP.requested = False
    train_temporal(tiny_context(tmp_path / "cut", heads_run.ds.path, over))
    a = load_checkpoint(full.run.checkpoint("temporal"))
    b = load_checkpoint(tmp_path / "cut" / "checkpoints" / "temporal.ckpt")
    assert a["step"] == b["step"]
    assert same_weights(a["nets"]["temporal"]["state_dict"], b["nets"]["temporal"]["state_dict"])
    # resumed, not run again from 0 (found by an audit: a seeded restart gives the same weights)
    steps = [r["step"] for r in read_log(tmp_path / "cut" / "logs" / "temporal.csv")]
    assert steps == [r["step"] for r in rows] and len(set(steps)) == len(steps)


def test_temporal_members_train_from_their_own_seeds_and_resume_into_the_same_merged_head(heads_run, tmp_path):
    import shutil

    from walkaid.checkpoint import build_net
    from walkaid.train.loop import STOP
    from walkaid.train.run import Run
    from walkaid.train.temporal import train_temporal

    single = {**GAN, "temporal": {"epochs": 2, "patience": 10}}
    over = {**GAN, "temporal": {"epochs": 2, "patience": 10, "members": 2}}
    for name in ("single", "full", "cut"):
        shutil.copytree(heads_run.run.path, tmp_path / name)
    train_temporal(tiny_context(tmp_path / "single", heads_run.ds.path, single))
    full = tiny_context(tmp_path / "full", heads_run.ds.path, over)
    summary = train_temporal(full)
    assert summary["members"] == 2 and [r["seed"] for r in summary["member_heads"]] == [0, 1000]
    members = [load_checkpoint(full.run.checkpoint(f"temporal-member{i}"))["nets"]["temporal"] for i in range(2)]
    single_head = load_checkpoint(tmp_path / "single" / "checkpoints" / "temporal.ckpt")["nets"]["temporal"]
    assert same_weights(members[0]["state_dict"], single_head["state_dict"])  # member 0 is the single head
    assert not same_weights(members[0]["state_dict"], members[1]["state_dict"])
    merged = build_net(load_checkpoint(full.run.checkpoint("temporal"))["nets"]["temporal"])
    assert (merged.cfg.reduced, merged.cfg.hidden) == (2 * full.cfg.temporal.reduced, 2 * full.cfg.temporal.hidden)

    class StopInSecondMember(Run):
        def log(self, stage: str, row: dict) -> None:
            super().log(stage, row)
            if stage == "temporal-member1" and row.get("step") == 2:
                STOP.requested = True

    with pytest.raises(Interrupted, match="temporal-member1"):
        train_temporal(tiny_context(tmp_path / "cut", heads_run.ds.path, over, run_class=StopInSecondMember))
    STOP.requested = False
    again = train_temporal(tiny_context(tmp_path / "cut", heads_run.ds.path, over))
    steady = lambda rows: [{k: v for k, v in r.items() if k != "elapsed_s"} for r in rows]  # noqa: E731
    assert steady(again["member_heads"]) == steady(summary["member_heads"])
    resumed = load_checkpoint(tmp_path / "cut" / "checkpoints" / "temporal.ckpt")["nets"]["temporal"]
    assert same_weights(resumed["state_dict"], merged.state_dict())


def test_sequences_never_cross_a_walk_boundary(tiny_data):
    from walkaid.train.data import open_dataset
    from walkaid.train.temporal import sequence_starts

    train = open_dataset(tiny_data).splits["train"]
    starts = sequence_starts(train, 6, 3)
    frames = starts[:, None] + np.arange(6)
    assert len(starts) and np.all(train.walk[frames] == train.walk[starts][:, None])
    assert np.all(np.diff(train.frame[frames], axis=1) == 1)


def test_balancing_weights_make_both_classes_count_the_same():
    from walkaid.train.temporal import balancing_weights, temporal_loss

    targets = torch.tensor([1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0])  # 6 traversable, 2 not
    w = balancing_weights(targets)
    positive = targets >= 0.5
    assert torch.isclose(w[positive].sum(), w[~positive].sum())
    assert torch.isclose(w.mean(), torch.tensor(1.0))
    # "always traversable" is no longer the cheapest constant answer
    y = targets.view(1, -1)
    always = torch.ones_like(y)
    never = torch.zeros_like(y)
    unweighted = temporal_loss(always, y, 0.5), temporal_loss(never, y, 0.5)
    weighted = temporal_loss(always, y, 0.5, w.view(1, -1)), temporal_loss(never, y, 0.5, w.view(1, -1))
    assert unweighted[0] < unweighted[1]
    assert torch.isclose(weighted[0], weighted[1])


def test_type_balancing_weighs_each_kind_of_obstacle_the_same():
    from walkaid.train.classifier import balancing_weights, type_balancing_weights

    targets = torch.tensor([1.0] * 6 + [0.0] * 6)
    hazard = torch.tensor([-1] * 6 + [0, 0, 0, 0, 1, -1])  # 4 walls, 1 pole, 1 blocked frame of no known kind
    w = type_balancing_weights(targets, hazard)
    blocked = targets < 0.5
    assert torch.isclose(w[blocked].sum(), w[~blocked].sum()) and torch.isclose(w.mean(), torch.tensor(1.0))
    assert torch.isclose(w[hazard == 0].sum(), w[hazard == 1].sum())  # the pole counts as much as the walls
    assert torch.isclose(w[11], balancing_weights(targets)[11])  # an unknown kind keeps its class weight
    assert torch.equal(type_balancing_weights(targets, torch.full((12,), -1)), balancing_weights(targets))


def test_cross_entropy_still_teaches_where_the_head_is_confidently_wrong():
    from walkaid.train.temporal import fit_term

    y = torch.tensor([0.0, 1.0, 1.0])
    logits = torch.tensor([8.0, 8.0, -8.0], requires_grad=True)  # wrong and sure / right and sure / wrong and sure
    grads = {}
    for kind in ("l1", "bce"):
        (grad,) = torch.autograd.grad(fit_term(torch.sigmoid(logits), y, kind).sum(), logits)
        grads[kind] = grad.abs()
    assert torch.all(grads["l1"][[0, 2]] < 1e-3)  # |y - y'| has all but stopped learning from its worst frames
    assert torch.all(grads["bce"][[0, 2]] > 0.99)
    assert grads["bce"][1] < 1e-3  # and neither pushes a frame it already has right
    with pytest.raises(ValueError, match="l1 or bce"):
        fit_term(torch.sigmoid(logits), y, "l2")


def test_temporal_trains_with_the_cross_entropy(heads_run, tmp_path):
    import shutil

    from walkaid.train.temporal import train_temporal

    over = {**GAN, "temporal": {"epochs": 3, "patience": 10, "fit_loss": "bce"}}
    shutil.copytree(heads_run.run.path, tmp_path / "run")
    ctx = tiny_context(tmp_path / "run", heads_run.ds.path, over)
    summary = train_temporal(ctx)
    rows = read_log(ctx.run.path / "logs" / "temporal.csv")
    per_epoch = len(rows) // 3
    assert summary["fit_loss"] == "bce" and np.isfinite(summary["val_loss"])
    assert _mean(rows[-per_epoch:], "loss") < _mean(rows[:per_epoch], "loss")


def with_hazards(dataset, out):
    """A copy of ``dataset`` that names what blocks each frame: two kinds, by walk."""
    import json
    import shutil

    shutil.copytree(dataset, out)
    for split in ("train", "val", "test"):
        truth, walk = np.load(out / split / "truth.npy"), np.load(out / split / "walk.npy")
        np.save(out / split / "hazard.npy", np.where(truth == 0, walk % 2, -1).astype(np.int8))
    meta = json.loads((out / "dataset.json").read_text())
    (out / "dataset.json").write_text(json.dumps({**meta, "hazard_types": ["box", "wall"]}))
    return out


def spy_on_type_weights(monkeypatch, module):
    """Record the hazard arrays ``module``'s type_balancing_weights is called with."""
    calls = []
    real = module.type_balancing_weights

    def spy(targets, hazard):
        calls.append(hazard.cpu().numpy().copy())
        return real(targets, hazard)

    monkeypatch.setattr(module, "type_balancing_weights", spy)
    return calls


def test_temporal_balances_kinds_of_obstacle_only_with_a_dataset_that_names_them(heads_run, tmp_path, monkeypatch):
    import shutil

    import walkaid.train.temporal as temporal
    from walkaid.errors import UserError

    over = {**GAN, "temporal": {"epochs": 2, "patience": 10, "balance_types": True}}
    shutil.copytree(heads_run.run.path, tmp_path / "run")
    with pytest.raises(UserError, match="hazard.npy"):
        temporal.train_temporal(tiny_context(tmp_path / "run", heads_run.ds.path, over))
    data = with_hazards(heads_run.ds.path, tmp_path / "data")
    calls = spy_on_type_weights(monkeypatch, temporal)
    summary = temporal.train_temporal(tiny_context(tmp_path / "run", data, over))
    assert summary["balance_types"] is True and np.isfinite(summary["val_loss"])
    train = np.load(data / "train" / "hazard.npy")
    (hazard,) = calls  # every frame of every copy, in the stores' order
    assert np.array_equal(hazard, np.tile(train, len(hazard) // len(train))) and set(hazard) == {-1, 0, 1}


def test_the_heads_balance_kinds_of_obstacle_on_their_labelled_frames(heads_run, tmp_path, monkeypatch):
    import shutil

    import walkaid.train.classifier as classifier

    over = {**GAN, "classifier": {"epochs": 2, "patience": 10, "balance_types": True}}
    shutil.copytree(heads_run.run.path, tmp_path / "run")
    for stale in (tmp_path / "run" / "checkpoints").glob("classifier*.ckpt"):
        stale.unlink()
    data = with_hazards(heads_run.ds.path, tmp_path / "data")
    calls = spy_on_type_weights(monkeypatch, classifier)
    ctx = tiny_context(tmp_path / "run", data, over)
    summary = classifier.train_classifier(ctx)
    assert summary["balance_types"] is True and len(calls) == 7  # one per feature ablation
    idx, _ = classifier.labelled_train_set(ctx)
    train = np.load(data / "train" / "hazard.npy")
    assert all(np.array_equal(c, train[idx % len(train)]) for c in calls)


def test_temporal_reads_only_the_features_it_is_given(heads_run, tmp_path):
    import shutil

    from walkaid.train.temporal import load_temporal, train_temporal

    over = {**GAN, "temporal": {"epochs": 2, "patience": 10, "features": "R+F", "reduced": 3}}
    shutil.copytree(heads_run.run.path, tmp_path / "run")
    ctx = tiny_context(tmp_path / "run", heads_run.ds.path, over)
    assert train_temporal(ctx)["features"] == "R+F"
    head = load_temporal(ctx)  # rebuilt from the checkpoint's own settings
    assert head.keys == ("R", "F") and head.lstm.input_size == 2 * 3


def test_temporal_features_are_the_heads_feature_sets():
    from typing import get_args

    from walkaid.nets import FEATURE_SETS
    from walkaid.train.config import TemporalStage

    assert get_args(TemporalStage.model_fields["features"].annotation) == FEATURE_SETS


def test_walk_streams_cover_every_frame_of_every_copy_once(tiny_data):
    from walkaid.train.data import open_dataset
    from walkaid.train.temporal import walk_streams

    train = open_dataset(tiny_data).splits["train"]
    streams = walk_streams(train, copies=2)
    assert len(streams) == 2 * len(np.unique(train.walk))
    assert np.array_equal(np.sort(np.concatenate(streams)), np.arange(2 * len(train)))
    for s in streams:  # one walk, in frame order
        local = s % len(train)
        assert len(np.unique(train.walk[local])) == 1 and np.all(np.diff(train.frame[local]) == 1)


def test_truth_targets_replace_the_reannotation_where_the_truth_is_known(heads_run):
    from walkaid.train.temporal import training_targets

    train = heads_run.ds.splits["train"]
    y = training_targets(heads_run)
    assert len(y) == 2 * len(train)  # the original frames, then the augmented copy
    known = train.truth >= 0
    assert known.any() and np.array_equal(y[: len(train)][known], train.truth[known])
    assert np.array_equal(y[len(train) :], y[: len(train)])


def test_the_heads_learn_from_every_truth_labelled_frame_of_both_copies(heads_run):
    from walkaid.train.classifier import labelled_train_set

    train = heads_run.ds.splits["train"]
    idx, y = labelled_train_set(heads_run)
    labelled = np.flatnonzero((train.hand_label >= 0) | (train.truth >= 0))
    assert np.array_equal(idx, np.concatenate([labelled, labelled + len(train)]))
    assert set(np.unique(y)) == {0.0, 1.0}


def test_stacked_stores_read_each_copy_in_place(heads_run):
    from walkaid.train.features import FeatureStore, train_stores

    names = ("train", "train-aug1")
    stores = {s: FeatureStore(heads_run.run.path / "cache" / f"features-{s}") for s in names}
    stacked, n = train_stores(heads_run, stores), len(stores["train"])
    idx = np.array([n + 3, 1, n, 2])
    got = stacked.get(idx)
    for row, i in enumerate(idx):
        copy = stores["train-aug1"] if i >= n else stores["train"]
        want = copy.get(np.array([i % n]))
        for a, b in zip(got[:3], want[:3]):
            assert torch.equal(a[row], b[0])
    # the augmented copy is another view of the same frames, not the same pixels
    assert not torch.equal(stacked.get(np.arange(n))[0], stacked.get(np.arange(n, 2 * n))[0])


@pytest.fixture(scope="module")
def source_checkpoint(heads_run):
    """A trained run's combined checkpoint (Gen, InvGen, Dis, classifier), as `--gan-from` takes it."""
    from walkaid.train.pipeline import write_final

    write_final(heads_run)
    return heads_run.run.path / "gonet.ckpt"


def test_a_run_started_from_a_checkpoint_keeps_its_gan_and_trains_the_rest(source_checkpoint, tiny_data, tmp_path):
    import torch

    from walkaid.checkpoint import load_checkpoint, load_nets
    from walkaid.cli import main

    run = tmp_path / "run"
    argv = ["train", "all", "--config", "tiny", "--data", str(tiny_data), "--out", str(run), "--gan-from", str(source_checkpoint),
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    source, result = load_nets(source_checkpoint), load_nets(run / "gonet-t.ckpt")
    for name in ("gen", "invgen", "dis"):  # the very weights of the source, untouched by the heads' training
        assert all(torch.equal(a, b) for a, b in zip(source[name].state_dict().values(), result[name].state_dict().values()))
    assert load_checkpoint(run / "gonet-t.ckpt")["invgen_lambda"] == load_checkpoint(source_checkpoint)["invgen_lambda"]
    theirs, ours = load_checkpoint(source_checkpoint)["stage_steps"], load_checkpoint(run / "gonet-t.ckpt")["stage_steps"]
    assert theirs["gan"] > 0 and {k: ours[k] for k in ("gan", "invgen")} == theirs  # the steps they trained, not this run's 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["gan_from"] == str(source_checkpoint) and summary["lambda_sweep"] == []
    assert set(summary["stage_wall_s"]) == {"classifier", "reannotate", "temporal"}  # the GAN and InvGen were not trained
    assert "GONet+T" in summary["accuracy"] and f"GAN: taken from `{source_checkpoint}`" in (run / "summary.md").read_text()
    assert not (run / "checkpoints" / "invgen-sweep0.ckpt").exists()


def test_a_dataset_without_positives_trains_heads_on_a_taken_gan(source_checkpoint, tiny_data, tmp_path, capsys):
    import shutil

    from walkaid.cli import main

    data = tmp_path / "no-positives"
    shutil.copytree(tiny_data, data)
    auto = np.load(data / "train" / "auto_positive.npy")
    np.save(data / "train" / "auto_positive.npy", np.zeros_like(auto))
    argv = ["train", "all", "--config", "tiny", "--data", str(data), "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "gan")]) == 2  # the GAN needs positives...
    assert "the GAN needs traversable examples" in capsys.readouterr().err
    assert main([*argv, "--out", str(tmp_path / "heads"), "--gan-from", str(source_checkpoint)]) == 0  # ...the heads do not
    assert (tmp_path / "heads" / "gonet-t.ckpt").is_file()


def test_gan_from_refuses_what_does_not_fit(source_checkpoint, heads_run, tiny_data, tmp_path, capsys):
    from walkaid.cli import main

    def refused(*argv) -> str:
        out = tmp_path / "out"
        assert main(["train", *argv, "--out", str(out), "--no-progress"]) == 2
        assert not out.exists()  # nothing written
        err = capsys.readouterr().err.strip()
        assert err.startswith("walkaid: error: ") and "\n" not in err
        return err

    base = ["--config", "tiny", "--data", str(tiny_data), "--gan-from"]
    gan_only = heads_run.run.path / "checkpoints" / "gan.ckpt"  # Gen and Dis, no InvGen
    assert "needs gen, invgen and dis" in refused("all", *base, str(gan_only))
    assert "no such checkpoint" in refused("all", *base, str(tmp_path / "nope.ckpt"))
    wide = tmp_path / "wide.yaml"
    wide.write_text("preset: tiny\nmodel: {width: 16}\n")
    assert "w = 8" in refused("all", "--config", str(wide), "--data", str(tiny_data), "--gan-from", str(source_checkpoint))
    assert "not with --resume or another stage" in refused("gan", *base, str(source_checkpoint))
    payload = torch.load(source_checkpoint, weights_only=True)
    torch.save({**payload, "view": {"fov_deg": 70.0, "pitch_deg": 20.0}}, tmp_path / "view.ckpt")
    assert "a 70° view pitched 20° down" in refused("all", *base, str(tmp_path / "view.ckpt"))
