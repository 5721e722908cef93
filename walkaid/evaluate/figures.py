"""Suite ``figures``: the paper's qualitative figures, from a trained mono run (and a stereo run).

- ``pairs.png``: input I and generated I' = Gen(InvGen(I)) for traversable and blocked test
  frames: the generator reproduces safe views and fails on obstacles.
- ``saliency.png``: mean saliency of GONet+TS (|d p / d input|, Simonyan et al. 2014, the
  maximum over colour channels, averaged over test frames) for the left and the right image;
  with no stereo run, GONet+T's single map (and the stereo one is listed as not produced).
- ``timeseries.png``: traversable probability of GONet, GONet+T (and GONet+TS) along two
  simulated walks: towards a glass door, and down a corridor with strong sunlight and window
  shadows on the floor (nothing to stop for). The walks are rendered here with the simulator
  (``straight_corridor``), through the dataset's own fisheye preprocessing.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from walkaid.errors import UserError
from walkaid.evaluate import metrics
from walkaid.evaluate.runs import fingerprints, frozen_gan, images, labelled, open_run
from walkaid.evaluate.tables import Report, pyplot, save_figure
from walkaid.metrics import called_traversable
from walkaid.nets import FeatureExtractor, GONet, GONetT

SPEED_MPS = 0.8
FPS = 3.0


def _models(ctx) -> dict:
    """GONet (classifier) and GONet+T (temporal, when trained) of a run."""
    from walkaid.checkpoint import build_net

    gen, dis, invgen = frozen_gan(ctx)
    extractor = FeatureExtractor(gen, invgen, dis).eval()
    out = {"gonet": GONet(extractor, build_net(ctx.completed("classifier")["nets"]["classifier"]).eval()).eval()}
    try:
        out["temporal"] = GONetT(extractor, build_net(ctx.completed("temporal")["nets"]["temporal"]).eval()).eval()
    except UserError:
        pass
    return out


# --------------------------------------------------------------------------- simulated walks


def corridor_walk(kind: str, duration_s: float, size_px: int, seed: int, stereo: bool = False):
    """Frames (BGR, mono or side-by-side stereo) and truth of a straight walk.

    ``glass_door``: a glass door across the corridor; the walker walks up to it and stops
    0.4 m short. ``shadows``: no hazard; windows on every wall and a strong low sun throw
    bright patches and frame shadows across the floor.
    """
    from walkaid.data.sim.generate import straight_corridor
    from walkaid.data.sim.camera import FisheyeLens
    from walkaid.data.sim.render import CameraPose, Renderer
    from walkaid.data.sim.simulate import STEREO_BASELINE_M
    from walkaid.data.sim.truth import GroundTruth

    n = max(2, int(duration_s * FPS))
    travel = SPEED_MPS * (n - 1) / FPS
    door_x = 1.0 + travel * 0.9 + 0.4
    hazards = [("glass_door", door_x, 0.0)] if kind == "glass_door" else []
    building = straight_corridor(seed, length_m=max(12.0, door_x + 4.0), hazards=hazards)
    if kind == "shadows":
        building.wall_window[:] = True
        light = building.lighting
        light.sun, light.sun_gain, light.shadow_strength = True, 2.4, 0.75
        light.sun_dir, light.sun_tan_elevation = (math.cos(1.2), math.sin(1.2)), math.tan(math.radians(25))
    renderer = Renderer(building, FisheyeLens(size_px), 0.0, seed=seed)
    truth = GroundTruth(building)
    frames, traversable, t_s = [], [], []
    for k in range(n):
        x = min(1.0 + SPEED_MPS * k / FPS, door_x - 0.4) if hazards else 1.0 + SPEED_MPS * k / FPS
        offsets = (STEREO_BASELINE_M / 2, -STEREO_BASELINE_M / 2) if stereo else (0.0,)
        views = [renderer.render(CameraPose(x, off, 1.0, 0.0))[0] for off in offsets]
        frames.append(np.hstack(views))
        traversable.append(bool(truth.at(x, 0.0, 0.0).traversable))
        t_s.append(k / FPS)
    return frames, np.array(traversable), np.array(t_s)


def preprocess(frames: list[np.ndarray], ctx, stereo: bool) -> torch.Tensor:
    """Simulator frames -> the run's network input: its dataset's fisheye preprocessing and view
    (``walkaid.data.fisheye``), then the run's model size."""
    import cv2

    from walkaid.data.fisheye import Preprocessor, View, fisheye_for_camera
    from walkaid.data.walk import CameraModel
    from walkaid.train.api import to_float

    dataset_size, model_size = ctx.ds.image_size, ctx.cfg.model.image_size
    h, w = frames[0].shape[:2]
    layout = "stereo-sbs" if stereo else "mono"
    # The circle the simulator records for a mono walk (walkaid.data.sim.simulate); unknown for stereo.
    camera = CameraModel() if stereo else CameraModel(cx_px=w / 2, cy_px=h / 2, radius_px=h / 2)
    pre = Preprocessor(fisheye_for_camera(camera, layout), (h, w), size=dataset_size, layout=layout,
                       view=View.from_meta(ctx.ds.meta.get("view")))
    out = []
    for frame in frames:
        img = pre.to_uint8(frame)
        if dataset_size != model_size:
            img = np.concatenate([cv2.resize(np.ascontiguousarray(img[..., c : c + 3]), (model_size, model_size),
                                             interpolation=cv2.INTER_AREA) for c in range(0, img.shape[-1], 3)], axis=-1)
        out.append(img)
    return to_float(torch.from_numpy(np.stack(out)).permute(0, 3, 1, 2).contiguous())


@torch.no_grad()
def probabilities(models: dict, x: torch.Tensor) -> dict[str, np.ndarray]:
    """Per frame: GONet's p, and the temporal model stepped through the walk from its initial state."""
    out = {"gonet": models["gonet"](x).numpy()}
    if "temporal" in models:
        model, state, p = models["temporal"], models["temporal"].initial_state(), []
        for i in range(len(x)):
            pi, state = model.step(x[i : i + 1], state)
            p.append(float(pi[0]))
        out["temporal"] = np.array(p)
    return out


# --------------------------------------------------------------------------- the figures


def _to_rgb(x: torch.Tensor) -> np.ndarray:
    """(C, S, S) in [-1, 1] -> (S, S, 3) uint8; stereo shows left | right."""
    img = ((x.clamp(-1, 1) + 1) * 127.5).round().byte().permute(1, 2, 0).numpy()
    return np.concatenate([img[..., :3], img[..., 3:6]], axis=1) if img.shape[-1] == 6 else img[..., :3]


def pairs_figure(report: Report, ctx, per_class: int, seed: int) -> dict:
    from walkaid.train.api import to_float

    idx, y = labelled(ctx, "test")
    rng = np.random.default_rng(seed)
    chosen = {cls: np.sort(rng.permutation(idx[(y > 0.5) == bool(cls)])[:per_class]) for cls in (1, 0)}
    gen, _, invgen = frozen_gan(ctx)
    plt = pyplot()
    cols = max(len(v) for v in chosen.values())
    if not cols:
        raise UserError(f"{ctx.ds.path}: the test split has no labelled frames to show")
    fig, axes = plt.subplots(4, cols, figsize=(1.6 * cols, 6.6), squeeze=False)
    residual = {}
    for r, cls in enumerate((1, 0)):
        x = to_float(images(ctx, "test", chosen[cls])) if len(chosen[cls]) else None
        with torch.no_grad():
            xr = gen(invgen(x)) if x is not None else None
        for c in range(cols):
            for k, (src, label) in enumerate(((x, "I"), (xr, "I'"))):
                ax = axes[2 * r + k, c]
                ax.axis("off")
                if src is not None and c < len(src):
                    ax.imshow(_to_rgb(src[c]))
                    if c == 0:
                        ax.set_title(f"{'traversable' if cls else 'blocked'}: {label}", fontsize=8, loc="left")
        residual["traversable" if cls else "blocked"] = float((x - xr).abs().mean()) if x is not None else None
    save_figure(fig, report.figure_path("pairs.png", "Input I (rows 1, 3) and generated I' (rows 2, 4): traversable (top) and blocked (bottom) test frames."), dpi=65)
    return {"frames": {("traversable" if k else "blocked"): v.tolist() for k, v in chosen.items()}, "mean_abs_residual": residual}


def saliency(model, x: torch.Tensor, temporal: bool) -> torch.Tensor:
    """|d p / d x| (B, C, S, S) for a batch of frames (the temporal model from its initial state)."""
    x = x.clone().requires_grad_(True)
    if temporal:
        p, _ = model.step(x, model.initial_state(len(x)))
    else:
        p = model(x)
    p.sum().backward()
    return x.grad.abs()


def saliency_figure(report: Report, mono, stereo, frames: int) -> dict:
    from walkaid.train.api import to_float

    ctx, label = (stereo, "GONet+TS") if stereo is not None else (mono, "GONet+T")
    models = _models(ctx)
    temporal = "temporal" in models
    model = models["temporal"] if temporal else models["gonet"]
    label = label if temporal else label.replace("+TS", "+S").replace("+T", "")
    idx, _ = labelled(ctx, "test")
    x = to_float(images(ctx, "test", idx[:: max(1, len(idx) // frames)][:frames]))
    grads = torch.cat([saliency(model, x[s : s + 16], temporal) for s in range(0, len(x), 16)])
    maps = {"left": grads[:, :3].amax(1).mean(0)} if grads.shape[1] == 6 else {"image": grads[:, :3].amax(1).mean(0)}
    if grads.shape[1] == 6:
        maps["right"] = grads[:, 3:6].amax(1).mean(0)
    plt = pyplot()
    fig, axes = plt.subplots(1, len(maps), figsize=(3.2 * len(maps), 3.2), squeeze=False)
    vmax = max(float(m.max()) for m in maps.values()) or 1.0
    for ax, (name, m) in zip(axes[0], maps.items()):
        im = ax.imshow(m.numpy(), cmap="inferno", vmin=0, vmax=vmax)
        ax.set_title(f"{label}: {name}", fontsize=9)
        ax.axis("off")
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8)
    save_figure(fig, report.figure_path("saliency.png", f"Mean saliency |dp/dI| of {label} over {len(x)} test frames."))
    if stereo is None:
        report.missing("GONet+TS saliency (left / right)", "no stereo run given (--stereo-run RUN); the map shown is the mono model's")
    lower = {k: float(v[v.shape[0] // 2 :].sum() / v.sum()) for k, v in maps.items()}
    return {"model": label, "frames": int(len(x)), "share_in_lower_half": lower,
            "mean": {k: float(v.mean()) for k, v in maps.items()}}


def timeseries_figure(report: Report, mono, stereo, walk_duration_s: float, seed: int) -> dict:
    from walkaid.data.sim.simulate import SimSettings

    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=False)
    models = {"mono": _models(mono)}
    if stereo is not None:
        models["stereo"] = _models(stereo)
    else:
        report.missing("GONet+TS time series", "no stereo run given (--stereo-run RUN)")
    data = {}
    walk_px = SimSettings().size_px  # rendered as a recorded walk is, then preprocessed as its dataset was
    for ax, kind in zip(axes, ("glass_door", "shadows")):
        frames, truth, t_s = corridor_walk(kind, walk_duration_s, walk_px, seed)
        series = {}
        p = probabilities(models["mono"], preprocess(frames, mono, False))
        series["GONet"] = p["gonet"]
        if "temporal" in p:
            series["GONet+T"] = p["temporal"]
        if "stereo" in models:
            sframes, _, _ = corridor_walk(kind, walk_duration_s, walk_px, seed, stereo=True)
            ps = probabilities(models["stereo"], preprocess(sframes, stereo, True))
            if "temporal" in ps:
                series["GONet+TS"] = ps["temporal"]
        for t0, blocked in zip(t_s, ~truth):
            if blocked:
                ax.axvspan(t0 - 0.5 / FPS, t0 + 0.5 / FPS, color="red", alpha=0.12, lw=0)
        for name, values in series.items():
            ax.plot(t_s, values, label=name, lw=1.4)
        ax.axhline(0.5, color="grey", lw=0.8, ls=":")
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel("P(traversable)")
        ax.set_title({"glass_door": "Walking up to a glass door (red: ground truth untraversable)",
                      "shadows": "Corridor with strong sunlight and window shadows (all traversable)"}[kind], fontsize=9)
        ax.legend(fontsize=7, loc="lower left")
        data[kind] = {"t_s": t_s, "truth_traversable": truth.astype(int), **{k: np.round(v, 4) for k, v in series.items()},
                      "accuracy": {k: float((called_traversable(v) == truth).mean()) for k, v in series.items()},
                      "balanced_accuracy": {k: metrics.balanced_accuracy(v, truth) for k, v in series.items()}}
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    save_figure(fig, report.figure_path("timeseries.png", "Traversable probability along two simulated walks."))
    return data


def timeseries_table(report: Report, timeseries: dict) -> None:
    """Each walk's frame accuracy and balanced accuracy per model, the floors and the ceiling of the same frames beside them."""
    table = report.table("Time series: frame accuracy along each simulated walk", [
        ("walk", "walk", ""), ("model", "model", ""), ("accuracy", "accuracy", "pct"),
        ("balanced_accuracy", "balanced accuracy", "pct"), ("frames", "frames", "")],
        caption="Balanced accuracy: the mean of the traversable and blocked recalls (a walk of one class only: that "
                "class's recall, so never warning is perfect on a walk with nothing in the way).")
    for walk, d in timeseries.items():
        for model, acc in d["accuracy"].items():
            table.rows.append({"walk": walk, "model": model, "accuracy": acc,
                               "balanced_accuracy": d["balanced_accuracy"][model], "frames": len(d["t_s"])})
        truth = np.asarray(d["truth_traversable"], np.float64)  # the floors and the ceiling of the same frames
        for name, p in (("always traversable", np.ones(len(truth))), ("always blocked", np.zeros(len(truth))), ("the truth", truth)):
            table.rows.append({"walk": walk, "model": name, "accuracy": metrics.accuracy(p, truth),
                               "balanced_accuracy": metrics.balanced_accuracy(p, truth), "frames": len(truth)})


def run_figures(run, out, *, command: str, stereo_run: str | None = None, walk_duration_s: float = 12.0, seed: int = 0) -> Path:
    if walk_duration_s < 1:
        raise UserError(f"--walk-seconds must be at least 1, got {walk_duration_s}")
    mono = open_run(run, None, need=("gan", "invgen", "classifier"))
    if mono.ds.channels != 3:
        raise UserError(f"{run}: a {mono.ds.channels}-channel run; figures needs a mono run (--run) and takes a stereo one as --stereo-run")
    stereo = open_run(stereo_run, None, need=("gan", "invgen", "classifier")) if stereo_run else None
    if stereo is not None and stereo.ds.channels != 6:
        raise UserError(f"{stereo_run}: a {stereo.ds.channels}-channel run; --stereo-run needs a stereo (6-channel) run")
    report = Report("figures", out, command, "Figures: I and I', saliency, prediction time series")
    report.seeds = {"frame choice and walks": seed}
    report.fingerprints = fingerprints(mono)
    if stereo is not None:
        report.fingerprints["stereo dataset"] = stereo.ds.fingerprint
    report.data["pairs"] = pairs_figure(report, mono, 6, seed)
    report.data["saliency"] = saliency_figure(report, mono, stereo, 64)
    report.data["timeseries"] = timeseries_figure(report, mono, stereo, walk_duration_s, seed)
    timeseries_table(report, report.data["timeseries"])
    r = report.data["pairs"]["mean_abs_residual"]
    report.table("Reconstruction of the frames shown", [("class", "class", ""), ("residual", "mean |I - I'|", "")]).rows += [
        {"class": k, "residual": v} for k, v in r.items()]
    s = report.data["saliency"]
    report.note(f"Saliency of {s['model']}: share of the gradient in the lower half of the view (the floor): "
                + ", ".join(f"{k} {100 * v:.0f}%" for k, v in s["share_in_lower_half"].items()) + ".")
    return report.write()
