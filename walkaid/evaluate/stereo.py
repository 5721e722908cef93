"""Suite ``stereo`` (the paper's Table III): stereo, temporal and re-annotation variants.

On the test split of a stereo dataset (6 channels: left RGB, right RGB) with a run trained on
it (``--run``), each row gives negative / positive accuracy (blocked / traversable recall),
accuracy, balanced accuracy, precision (of "traversable" calls), Hz and size, with the floors
(always traversable, always blocked) and the ceiling (the truth) on the same frames:

- RGB-D GONet: a run on a 4-channel RGB-D dataset (``--rgbd-run``), on its own test split;
- disparity baseline: OpenCV StereoSGBM disparity of left / right -> two FC layers, trained
  on the same labelled train frames as GONet;
- GONet, GONet + re-annotation, GONet+T: a mono run (``--mono-run``) applied to the LEFT
  images of the same stereo test frames;
- GONet+S, GONet+S + re-annotation, GONet+TS: the stereo run itself.

A row whose run (or stage) is missing is listed under "Not produced" with the reason; no
number is ever filled in for it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from walkaid.data.fisheye import View
from walkaid.errors import UserError
from walkaid.outdir import require_empty_dir
from walkaid.evaluate import baselines, metrics
from walkaid.evaluate.runs import fingerprints, frozen_gan, labelled, labelled_train_frames, open_run
from walkaid.evaluate.tables import Report, bar_chart
from walkaid.nets import FeatureExtractor, Features, GONet


DEPTH_RANGE_M = 8.0


def write_rgbd_dataset(src: str | Path, out: str | Path, depth_range_m: float = DEPTH_RANGE_M) -> Path:
    """A 4-channel RGB-D dataset (for the RGB-D GONet row) from a mono dataset with depth.npy.

    The 4th channel is depth as uint8: 255 * min(d, depth_range_m) / depth_range_m (0 where the
    fisheye mask is). Every other array is copied; the fingerprint is recomputed. Then
    ``walkaid train all --data OUT --out RUN`` trains the RGB-D GONet and ``--rgbd-run`` evaluates it.
    """
    import json
    import shutil

    from walkaid.data.dataset import SPLITS, fingerprint, load_dataset

    ds, out = load_dataset(src), Path(out)
    if ds.channels != 3 or not ds.meta.get("depth"):
        raise UserError(f"{src}: an RGB-D dataset is made from a mono dataset with depth.npy (walkaid dataset build --depth)")
    require_empty_dir(out, "pick a new --out; nothing is overwritten")
    for split in SPLITS:
        (out / split).mkdir(parents=True, exist_ok=True)
        s = ds.splits[split]
        rgbd = np.lib.format.open_memmap(out / split / "images.npy", "w+", np.uint8, (len(s), ds.image_size, ds.image_size, 4))
        for start in range(0, len(s), 512):
            d = np.clip(np.asarray(s.depth[start : start + 512], np.float32), 0, depth_range_m)
            rgbd[start : start + 512, ..., :3] = s.images[start : start + 512]
            rgbd[start : start + 512, ..., 3] = np.round(255 * d / depth_range_m).astype(np.uint8)
        rgbd.flush()
        kinds = ("hazard",) if ds.meta.get("hazard_types") is not None else ()  # what blocks each frame, when recorded
        for name in ("auto_positive", "hand_label", "truth", "walk", "frame", "t_s", *kinds):
            shutil.copyfile(Path(src) / split / f"{name}.npy", out / split / f"{name}.npy")
    meta = {**ds.meta, "channels": 4, "layout": "mono", "depth": False, "fingerprint": fingerprint(out),
            "rgbd": {"from": str(Path(src).resolve()), "from_fingerprint": ds.fingerprint, "depth_range_m": depth_range_m}}
    (out / "dataset.json").write_text(json.dumps(meta, indent=2) + "\n")
    return out


class ArrayStore:
    """In-memory features of one split with the FeatureStore interface (``get``), for frames
    the run's own cache does not hold (e.g. a mono model on a stereo dataset's left images)."""

    def __init__(self, arrays: dict[str, np.ndarray]):
        self.arrays = arrays

    def __len__(self) -> int:
        return len(self.arrays["R"])

    def get(self, idx, keys=("R", "D", "F"), device="cpu") -> Features:
        out = {k: torch.from_numpy(self.arrays[k][np.asarray(idx)].astype(np.float32)) for k in keys}
        return Features(out.get("R"), out.get("D"), out.get("F"), None)


def split_features(extractor: FeatureExtractor, split, size: int, channels: slice = slice(None)) -> ArrayStore:
    """phi_R, phi_D, phi_F (float16) of every frame of ``split``, images cut to ``channels``."""
    from walkaid.train.api import load_images, to_float

    arrays: dict[str, list] = {"R": [], "D": [], "F": []}
    with torch.no_grad():
        for start in range(0, len(split), 64):
            x = to_float(load_images(split, np.arange(start, min(len(split), start + 64)), size)[:, channels])
            f = extractor(x)
            for k, t in zip("RDF", (f.residual, f.dis_residual, f.dis_features)):
                arrays[k].append(torch.flatten(t, 1).numpy().astype(np.float16))
    return ArrayStore({k: np.concatenate(v) if v else np.zeros((0, 1), np.float16) for k, v in arrays.items()})


def run_rows(ctx, names: tuple[str, str, str], split, test_idx, test_y, channels: slice = slice(None)) -> tuple[list[dict], list[tuple[str, str]]]:
    """GONet, GONet + re-annotation and the temporal head of one run, on ``split``'s frames ``test_idx``.

    ``names`` are the three rows' names. Returns the rows and the (row, reason) pairs it could not produce.
    """
    from walkaid.checkpoint import build_net
    from walkaid.train.api import predict, stream

    gen, dis, invgen = frozen_gan(ctx)
    extractor = FeatureExtractor(gen, invgen, dis).eval()
    size, threshold = ctx.cfg.model.image_size, ctx.cfg.classifier.threshold
    store = split_features(extractor, split, size, channels)
    n_in = extractor.cfg.channels
    x1 = torch.zeros(1, n_in, size, size)
    rows, missing = [], []
    for name, stage in zip(names, ("classifier", "reannotate", "temporal")):
        try:
            payload = ctx.completed(stage)
        except UserError as exc:
            missing.append((name, f"{ctx.run.path}: stage {stage} not complete ({exc})"))
            continue
        if stage == "temporal":
            head = build_net(payload["nets"]["temporal"]).eval()
            p = stream(head, store, split, ctx.device)[test_idx]
            state = head.initial_state()
            with torch.no_grad():
                hz = metrics.frames_per_second(lambda: head.step(extractor(x1), state))
            size_info = metrics.model_size(extractor, head)
        else:
            head = build_net(payload["nets"]["classifier"]).eval()
            p = predict(head, store, test_idx, ctx.device)
            model = GONet(extractor, head).eval()
            with torch.no_grad():
                hz = metrics.frames_per_second(lambda: model(x1))
            size_info = metrics.model_size(model)
        rows.append({"method": name, **metrics.scores(p, test_y, threshold), "hz": hz, **size_info, "run": str(ctx.run.path)})
    return rows, missing


def disparity_row(ctx, test_idx, test_y, seed: int) -> tuple[dict, dict]:
    """The StereoSGBM disparity -> 2 FC baseline on the stereo run's labelled train set."""
    from walkaid.train.api import load_images

    size = ctx.cfg.model.image_size
    train_idx, train_y = labelled_train_frames(ctx)
    val_idx, val_y = labelled(ctx, "val")

    def stereo_images(split, idx) -> np.ndarray:
        return load_images(ctx.ds.splits[split], idx, size).permute(0, 2, 3, 1).numpy()  # (n, S, S, 6)

    def disparities(split, idx):
        return baselines.disparity_maps(stereo_images(split, idx))

    model, info = baselines.train_disparity(disparities("train", train_idx), train_y, disparities("val", val_idx), val_y, seed=seed)
    with torch.no_grad():
        p = model(torch.from_numpy(disparities("test", test_idx))).numpy()
    one = stereo_images("test", test_idx[:1])

    def per_frame():
        with torch.no_grad():
            model(torch.from_numpy(baselines.disparity_maps(one)))

    row = {"method": "disparity (StereoSGBM) + 2 FC", **metrics.scores(p, test_y, ctx.cfg.classifier.threshold),
           "hz": metrics.frames_per_second(per_frame), **metrics.model_size(model), "run": "trained here"}
    return row, {**info, "train_frames": int(len(train_idx))}


def mono_rows_dataset(ctx, mono, mono_data: str | None):
    """The stereo dataset the mono run reads its left images from: the stereo run's own, or
    ``mono_data`` (the same walks built with the mono run's view), which must hold the same test frames."""
    from walkaid.train.api import open_dataset

    ds = ctx.ds
    if mono_data is not None:
        ds = open_dataset(mono_data)
        if ds.channels != 6:
            raise UserError(f"--mono-data {mono_data}: {ds.channels}-channel images; it must be the stereo walks (6 channels)")
        mine, theirs = ctx.ds.splits["test"], ds.splits["test"]
        if len(mine) != len(theirs) or any(not np.array_equal(getattr(mine, k), getattr(theirs, k)) for k in ("walk", "frame", "truth", "hand_label")):
            raise UserError(f"--mono-data {mono_data}: its test split is not the same frames as {ctx.ds.path}'s "
                            "(build it from the same walks with the same --seed and split options)")
    mono_view, data_view = View.from_meta(mono.ds.meta.get("view")), View.from_meta(ds.meta.get("view"))
    if mono_view != data_view:
        raise UserError(f"{mono.run.path} was trained on {mono_view.describe()} but {ds.path} holds {data_view.describe()}: "
                        "build the stereo walks again with the mono dataset's --view-fov and --view-pitch and pass it as --mono-data")
    return ds


def run_stereo(run, data, out, *, command: str, mono_run: str | None = None, mono_data: str | None = None,
               rgbd_run: str | None = None, seed: int = 0) -> Path:
    ctx = open_run(run, data, need=("gan", "invgen", "classifier"))
    if ctx.ds.channels != 6:
        raise UserError(f"{ctx.ds.path}: {ctx.ds.channels}-channel images; the stereo suite needs a stereo dataset (6 channels) and a run on it")
    mono = open_run(mono_run, None, need=("gan", "invgen")) if mono_run else None
    if mono is not None and mono.ds.channels != 3:
        raise UserError(f"{mono_run}: a {mono.ds.channels}-channel run; --mono-run needs a mono (3-channel) run")
    if mono_data is not None and mono is None:
        raise UserError("--mono-data is read with --mono-run only (the mono run's view of the stereo walks)")
    mono_ds = mono_rows_dataset(ctx, mono, mono_data) if mono is not None else None
    rgbd = open_run(rgbd_run, None, need=("gan", "invgen")) if rgbd_run else None
    if rgbd is not None and rgbd.ds.channels != 4:
        raise UserError(f"{rgbd_run}: a {rgbd.ds.channels}-channel run; --rgbd-run needs a run on a 4-channel RGB-D dataset")
    started = time.monotonic()
    split = ctx.ds.splits["test"]
    test_idx, test_y = labelled(ctx, "test")
    if not len(test_idx):
        raise UserError(f"{ctx.ds.path}: the test split has no labelled frames")

    report = Report("stereo", out, command, "Table III: stereo, temporal and re-annotation variants")
    report.seeds = {"disparity baseline": seed}
    report.fingerprints = fingerprints(ctx)
    table = report.table("Test split", [
        ("method", "method", ""), ("negative_accuracy", "negative accuracy", "pct"), ("positive_accuracy", "positive accuracy", "pct"),
        ("accuracy", "accuracy", "pct"), ("balanced_accuracy", "balanced accuracy", "pct"), ("precision", "precision", "pct"),
        ("hz", "Hz", ""), ("params", "params", ""), ("mb", "MB", ""), ("frames", "test frames", "")],
        caption=f"Stereo test split: {len(test_idx)} labelled frames ({int(test_y.sum())} traversable). Negative / positive "
                "accuracy = recall of blocked / traversable frames; balanced accuracy = their mean; precision = of the "
                "frames called traversable, the fraction that are. Hz: batch 1, CPU, this machine. The floors and the "
                "ceiling are scored on the same stereo test frames.")

    if rgbd is None:
        report.missing("RGB-D GONet", "no run on a 4-channel RGB-D dataset given (--rgbd-run RUN; make the dataset with "
                       "walkaid.evaluate.stereo.write_rgbd_dataset from a mono dataset built with --depth, then walkaid train all "
                       "--data DATASET --out RUN)")
    else:
        r_idx, r_y = labelled(rgbd, "test")
        rows, missing = run_rows(rgbd, ("RGB-D GONet", "RGB-D GONet + re-annotation", "RGB-D GONet+T"), rgbd.ds.splits["test"], r_idx, r_y)
        table.rows += rows[:1]
        report.fingerprints["rgbd dataset"] = rgbd.ds.fingerprint
        report.note(f"RGB-D GONet is scored on its own dataset's test split ({len(r_idx)} frames), not the stereo one.")
        for name, reason in missing[:1]:
            report.missing(name, reason)

    row, info = disparity_row(ctx, test_idx, test_y, seed)
    table.rows.append(row)
    report.data["disparity"] = info

    if mono is None:
        for name in ("GONet", "GONet + re-annotation", "GONet+T"):
            report.missing(name, "no mono run given (--mono-run RUN: a run on the left images, applied to the stereo test frames)")
    else:
        rows, missing = run_rows(mono, ("GONet", "GONet + re-annotation", "GONet+T"), mono_ds.splits["test"], test_idx, test_y, channels=slice(0, 3))
        table.rows += rows
        for name, reason in missing:
            report.missing(name, reason)
        report.fingerprints["mono run dataset"] = mono.ds.fingerprint
        report.note("The mono rows apply the mono run to the left camera's images of the stereo test frames.")
        if mono_ds is not ctx.ds:
            report.fingerprints["mono rows' stereo dataset"] = mono_ds.fingerprint
            report.note(f"The mono run sees {View.from_meta(mono_ds.meta.get('view')).describe()}: its rows read the left images "
                        f"of {mono_ds.path.name}, the same stereo walks and test frames built with that view.")

    rows, missing = run_rows(ctx, ("GONet+S", "GONet+S + re-annotation", "GONet+TS"), split, test_idx, test_y)
    table.rows += rows
    for name, reason in missing:
        report.missing(name, reason)
    bar_chart(report.figure_path("accuracy.png", "Accuracy and balanced accuracy of every row produced."),
              [r["method"] for r in table.rows], {"accuracy": [r["accuracy"] for r in table.rows],
                                                  "balanced accuracy": [r["balanced_accuracy"] for r in table.rows]},
              "fraction", "Table III (test split)")
    # The floors and the ceiling under the same definitions, on the same frames
    table.rows += metrics.reference_rows(test_y)
    report.note(f"Computed in {time.monotonic() - started:.0f} s.")
    return report.write()
