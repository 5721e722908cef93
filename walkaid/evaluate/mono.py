"""Suite ``mono`` (the paper's Table II): baselines and GONet's feature sets on one camera.

Every row is scored on the run's test split (held-out buildings) and measured for speed
(frames per second, batch 1, this machine's ``--threads``) and size (parameters, MB):

- autoencoder: InvGen's + Gen's structure trained from scratch, L2 on the train positives;
  reconstruction error, threshold chosen on validation;
- latent search (AnoGAN-style): z optimised by back-propagation through the run's Gen for K
  steps, from InvGen's z and from a random z; the final loss, threshold on validation (on a
  stratified sample of ``latent_frames`` frames per split: it is slow, which is the point);
- InvGen reconstruction error |I - Gen(InvGen(I))| alone, threshold on validation;
- supervised CNN: the discriminator's architecture trained from scratch on GONet's labelled set;
- ResNet-50 / ResNet-152 ImageNet features + a linear head (only when a weights file is given);
- GONet with R, D, F, R+D, D+F, R+F, R+D+F (the run's trained heads, probability >= threshold).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from walkaid.evaluate import baselines, metrics
from walkaid.evaluate.runs import (
    fingerprints, frozen_gan, images, invgen_lambda, labelled, labelled_train_frames, open_run, subsample,
)
from walkaid.evaluate.tables import Report, pyplot, save_figure
from walkaid.nets import FEATURE_SETS, FeatureExtractor, GONet


def _threshold_rows(val_err: np.ndarray, val_y: np.ndarray, test_err: np.ndarray, test_y: np.ndarray) -> dict:
    """Reconstruction errors -> threshold chosen on validation (accuracy) -> test scores."""
    threshold = -metrics.choose_threshold(-val_err, val_y, "accuracy")  # traversable when error <= threshold
    test_scores = metrics.scores(-test_err, test_y, -threshold)
    return {**test_scores, "threshold": threshold, "val_accuracy": metrics.accuracy(-val_err, val_y, -threshold)}


def _speed(fn, x1: torch.Tensor, frames: int = 20) -> float:
    with torch.no_grad():
        return metrics.frames_per_second(lambda: fn(x1), frames=frames)


RESNET_SIZE_RANGE = (32, 1024)


def run_mono(run, data, out, *, command: str, resnet50: str | None = None, resnet152: str | None = None,
             resnet_size: int = 224, latent_steps: int = 100, latent_frames: int = 100,
             baseline_minutes: float = 5.0, seed: int = 0) -> Path:
    from walkaid.checkpoint import build_net
    from walkaid.errors import UserError
    from walkaid.train.api import gan_config, predict, run_feature_stores, to_float

    if latent_steps < 1 or latent_frames < 2:
        raise UserError(f"--latent-steps must be >= 1 and --latent-frames >= 2, got {latent_steps}, {latent_frames}")
    if baseline_minutes <= 0:
        raise UserError(f"--baseline-minutes must be positive, got {baseline_minutes}")
    if not RESNET_SIZE_RANGE[0] <= resnet_size <= RESNET_SIZE_RANGE[1]:  # ResNet halves its input 5 times
        raise UserError(f"--resnet-size must be {RESNET_SIZE_RANGE[0]} to {RESNET_SIZE_RANGE[1]} px, got {resnet_size}")
    ctx = open_run(run, data, need=("gan", "invgen", "classifier"))
    for depth, path in ((50, resnet50), (152, resnet152)):
        if path is not None and not Path(path).is_file():
            raise UserError(f"{path}: no such ResNet-{depth} weights file")
    gen, dis, invgen = frozen_gan(ctx)
    cfg, lam, threshold = gan_config(ctx), invgen_lambda(ctx), ctx.cfg.classifier.threshold
    (val_idx, val_y), (test_idx, test_y) = labelled(ctx, "val"), labelled(ctx, "test")
    if not len(val_idx) or not len(test_idx) or len(np.unique(val_y)) < 2:
        raise UserError(f"{ctx.ds.path}: the val split needs labelled frames of both classes and the test split labelled frames")
    train_idx, train_y = labelled_train_frames(ctx)
    x_val, x_test = images(ctx, "val", val_idx), images(ctx, "test", test_idx)
    x1 = to_float(x_test[:1])
    max_s = 60 * baseline_minutes

    report = Report("mono", out, command, "Table II: one camera, GONet against the baselines")
    report.seeds = {"baselines": seed, "latent search sample / random z": seed}
    report.fingerprints = fingerprints(ctx)
    table = report.table("Test accuracy, speed and size", [
        ("method", "method", ""), ("accuracy", "accuracy", "pct"), ("balanced_accuracy", "balanced accuracy", "pct"),
        ("positive_accuracy", "traversable recall", "pct"),
        ("negative_accuracy", "blocked recall", "pct"), ("hz", "Hz", ""), ("params", "params", ""), ("mb", "MB", ""),
        ("frames", "test frames", ""), ("how", "decision", "")],
        caption=f"Test split: held-out buildings ({len(test_idx)} labelled frames, {int(test_y.sum())} traversable). "
                f"Hz: batch 1 on this machine's CPU, {torch.get_num_threads()} thread(s), median of 20 frames.")
    details: dict = {}

    # (1) Autoencoder trained from scratch on the train positives
    positives = np.flatnonzero(ctx.ds.splits["train"].auto_positive)
    val_pos = val_idx[val_y > 0.5]
    ae, info = baselines.train_autoencoder(cfg, images(ctx, "train", positives), x_val[val_y > 0.5] if len(val_pos) else x_val[:0],
                                           seed=seed, max_s=max_s, epochs=1000, batch_size=ctx.cfg.gan.batch_size)
    err = lambda x: baselines.absolute_error(x, ae(x))  # noqa: E731
    row = _threshold_rows(baselines.batched(err, x_val), val_y, baselines.batched(err, x_test), test_y)
    table.rows.append({"method": "autoencoder (reconstruction error)", **row, "hz": _speed(ae, x1), **metrics.model_size(ae),
                       "how": "error <= threshold (val)"})
    details["autoencoder"] = {**info, **row}

    # (2) Latent search by back-propagation (AnoGAN-style), from InvGen's z and from a random z
    lv_idx, lv_y = subsample(np.arange(len(val_idx)), val_y, latent_frames, seed)
    lt_idx, lt_y = subsample(np.arange(len(test_idx)), test_y, latent_frames, seed + 1)
    for start in ("InvGen", "random"):
        def search(x: torch.Tensor, start=start) -> torch.Tensor:
            z0 = invgen(x) if start == "InvGen" else torch.randn(len(x), cfg.latent, generator=torch.Generator().manual_seed(seed))
            return baselines.latent_search(gen, dis, x, z0, steps=latent_steps, lam=lam)[0]

        t0 = time.monotonic()
        val_err = baselines.batched(search, x_val[lv_idx], batch=64)
        test_err = baselines.batched(search, x_test[lt_idx], batch=64)
        row = _threshold_rows(val_err, lv_y, test_err, lt_y)
        nets = (gen, dis, invgen) if start == "InvGen" else (gen, dis)
        table.rows.append({"method": f"latent search, K={latent_steps}, z0 from {start}", **row,
                           "hz": metrics.frames_per_second(lambda: search(x1), frames=3, warmup=1), **metrics.model_size(*nets),
                           "how": "loss <= threshold (val)"})
        details[f"latent_search_{start}"] = {**row, "steps": latent_steps, "seconds": round(time.monotonic() - t0, 1)}
    table.rows += [{**row, "method": f"{row['method']}, on the latent search sample", "how": "no model"}
                   for row in metrics.reference_rows(lt_y, threshold)]  # its floors: the sample's, not all test frames'

    # (3) InvGen's reconstruction error alone
    err = lambda x: baselines.absolute_error(x, gen(invgen(x)))  # noqa: E731
    row = _threshold_rows(baselines.batched(err, x_val), val_y, baselines.batched(err, x_test), test_y)
    table.rows.append({"method": "InvGen reconstruction error", **row, "hz": _speed(lambda x: gen(invgen(x)), x1),
                       **metrics.model_size(invgen, gen), "how": "error <= threshold (val)"})
    details["invgen_error"] = row

    # (4) Supervised CNN from scratch on GONet's labelled set
    cnn, info = baselines.train_cnn(cfg, images(ctx, "train", train_idx), train_y, x_val, val_y, seed=seed, max_s=max_s,
                                    epochs=1000, batch_size=ctx.cfg.classifier.batch_size)
    row = metrics.scores(baselines.batched(cnn, x_test), test_y, threshold)
    table.rows.append({"method": "supervised CNN (Dis architecture, from scratch)", **row, "hz": _speed(cnn, x1),
                       **metrics.model_size(cnn), "how": f"p >= {threshold}"})
    details["supervised_cnn"] = {**info, **row, "train_frames": int(len(train_idx))}

    # (5) ResNet features + linear head, when weights are given
    for depth, path in ((50, resnet50), (152, resnet152)):
        if path is None:
            report.missing(f"ResNet-{depth} + linear head", f"no ImageNet weights file given (--resnet{depth} PATH; nothing can be downloaded here)")
            continue
        row, info = _resnet_row(ctx, depth, path, resnet_size, train_idx, train_y, x_val, val_y, x_test, test_y, x1, seed)
        table.rows.append(row)
        details[f"resnet{depth}"] = info

    # (6) GONet, every feature set (the run's trained heads on the frozen features)
    stores = run_feature_stores(ctx)
    extractor = FeatureExtractor(gen, invgen, dis).eval()
    for features in FEATURE_SETS:
        head = build_net(ctx.completed("classifier-" + features.replace("+", ""))["nets"]["classifier"]).eval()
        p = predict(head, stores["test"], test_idx, ctx.device)
        model = GONet(extractor, head).eval()
        row = metrics.scores(p, test_y, threshold)
        table.rows.append({"method": f"GONet {features}", **row, "hz": _speed(model, x1), **metrics.model_size(model),
                           "how": f"p >= {threshold}"})
        details[f"gonet_{features}"] = row

    # (7) The floors and the ceiling under the same definitions
    table.rows += [{**row, "how": "no model"} for row in metrics.reference_rows(test_y, threshold)]
    report.data.update(details=details, train_labelled_frames=int(len(train_idx)), invgen_lambda=lam,
                       model=ctx.cfg.model.model_dump())
    report.note(f"Model {cfg.image_size} px, w = {cfg.width}, latent {cfg.latent}; baselines trained from scratch with a "
                f"{baseline_minutes} min time box each (early stopping on validation).")
    report.note(f"The latent search rows are scored on a stratified sample of at most {latent_frames} val and test frames; "
                "the other rows on all test frames; the floors and the ceiling are scored on both.")
    _plot(report, table.rows)
    return report.write()


def _resnet_row(ctx, depth, path, size, train_idx, train_y, x_val, val_y, x_test, test_y, x1, seed):
    from walkaid.evaluate.resnet import imagenet_input, load_resnet
    net = load_resnet(path, depth)
    feats = lambda x: net.features(imagenet_input(x, size))  # noqa: E731
    f_train = baselines.batched(feats, images(ctx, "train", train_idx), batch=16)
    f_val, f_test = baselines.batched(feats, x_val, batch=16), baselines.batched(feats, x_test, batch=16)
    head, info = baselines.train_linear(f_train, train_y, f_val, val_y, seed=seed)
    with torch.no_grad():
        p = torch.sigmoid(head(torch.from_numpy(f_test)).squeeze(1)).numpy()
    threshold = ctx.cfg.classifier.threshold
    row = metrics.scores(p, test_y, threshold)
    hz = _speed(lambda x: head(feats(x)), x1, frames=5)
    return ({"method": f"ResNet-{depth} features + linear head ({size} px)", **row, "hz": hz,
             **metrics.model_size(net, head), "how": f"p >= {threshold}"}, {**info, **row, "weights": str(path)})


def _plot(report: Report, rows: list[dict]) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for r in rows:
        if r.get("hz") is None:  # the floors and the ceiling of all test frames: lines (the sample's: the table)
            if not r["method"].endswith("on the latent search sample"):
                ax.axhline(r["accuracy"], color="grey", ls=":", lw=1)
            continue
        ax.scatter(r["hz"], r["accuracy"], s=20)
        ax.annotate(r["method"].split(" (")[0].replace("latent search, ", "LS "), (r["hz"], r["accuracy"]), fontsize=6,
                    xytext=(3, 2), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("frames per second (batch 1, CPU)")
    ax.set_ylabel("test accuracy")
    ax.set_title("Table II: accuracy against speed", fontsize=10)
    ax.grid(alpha=0.3)
    save_figure(fig, report.figure_path("accuracy_vs_speed.png", "Test accuracy against speed, every row of the table."))
