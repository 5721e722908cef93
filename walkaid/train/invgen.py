"""Stage 2: the inverse generator, with Gen and Dis frozen.

    L(z) = (1 - lambda) * |I - Gen(InvGen(I))| + lambda * |f(I) - f(Gen(InvGen(I)))|,  f = Dis.features

(mean absolute errors), on the same positives as the GAN, fully augmented (mirror, exposure,
blur, sensor noise, JPEG: ``augment``), so that a noisy or soft view maps to the code of the
clean one. lambda is chosen on the validation
split: each value of ``invgen.lambdas`` is trained on a short schedule from the same
initialisation, scored, and the best one trained on the full schedule. The score does not
depend on lambda itself: how well the reconstruction residuals |I - I'| and |f(I) - f(I')|
separate the validation split's hand-labelled traversable from untraversable frames (ROC
AUC, the mean of the two); without both classes there, the lowest pixel residual on
validation positives. The sweep is written to RUN/invgen_sweep.csv and .md.
"""

from __future__ import annotations

import numpy as np
import torch

from walkaid.checkpoint import build_net, save_checkpoint
from walkaid.errors import UserError
from walkaid.metrics import rank_auc
from walkaid.nets import Dis, Gen, InvGen, init_dcgan_weights
from walkaid.train.augment import augment, step_rng
from walkaid.train.data import load_images, to_float
from walkaid.train.distributed import barrier, unwrap, wrap
from walkaid.train.gan import adam, gan_config, load_gan, positive_indices
from walkaid.train.loop import rng_state, set_rng_state, train_epochs
from walkaid.train.inherit import taken_from
from walkaid.train.run import Context


@torch.no_grad()
def residual_scores(ctx: Context, invgen: InvGen, gen: Gen, dis: Dis, split: str, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame mean |I - I'| and mean |f(I) - f(I')|."""
    invgen.eval()
    images = load_images(ctx.ds.splits[split], idx, ctx.cfg.model.image_size)
    pixel, feature = [], []
    for start in range(0, len(idx), 128):
        x = to_float(images[start : start + 128]).to(ctx.device)
        xr = gen(invgen(x))
        pixel.append((x - xr).abs().flatten(1).mean(1).cpu())
        feature.append((dis.features(x) - dis.features(xr)).abs().flatten(1).mean(1).cpu())
    invgen.train()
    return torch.cat(pixel).numpy(), torch.cat(feature).numpy()


def validation_metrics(ctx: Context, invgen: InvGen, gen: Gen, dis: Dis) -> dict:
    val, n_max = ctx.ds.splits["val"], ctx.cfg.invgen.val_frames
    rng = np.random.default_rng([ctx.cfg.seed, 2])
    positives = positive_indices(ctx, "val")
    positives = np.sort(rng.permutation(positives)[:n_max])
    metrics: dict = {}
    if len(positives):
        pixel, feature = residual_scores(ctx, invgen, gen, dis, "val", positives)
        metrics.update(val_pixel_l1=float(pixel.mean()), val_feature_l1=float(feature.mean()))
    labelled = np.sort(rng.permutation(val.labelled)[:n_max])
    labels = val.hand_label[labelled]
    if (labels == 1).any() and (labels == 0).any():
        pixel, feature = residual_scores(ctx, invgen, gen, dis, "val", labelled)
        metrics.update(auc_R=rank_auc(pixel[labels == 0], pixel[labels == 1]), auc_D=rank_auc(feature[labels == 0], feature[labels == 1]))
        metrics["score"] = (metrics["auc_R"] + metrics["auc_D"]) / 2
    elif "val_pixel_l1" in metrics:
        metrics["score"] = -metrics["val_pixel_l1"]
    else:
        metrics["score"] = 0.0
    return metrics


def fit_invgen(ctx: Context, name: str, lam: float, epochs: int, max_minutes: float | None, gen: Gen, dis: Dis) -> dict:
    """Train one InvGen run (resumable under checkpoints/NAME.ckpt); returns its summary."""
    st, seed = ctx.cfg.invgen, ctx.cfg.seed
    resumed = ctx.resumable(name)
    if resumed is not None and resumed.get("invgen_lambda", lam) != lam:
        raise UserError(
            f"{ctx.run.checkpoint(name)}: trained with lambda {resumed['invgen_lambda']}, but invgen.lambdas in config.yaml now "
            f"gives it {lam} (a resumed run keeps the sweep it made; try other lambdas in a new --out)"
        )
    if resumed is not None and resumed.get("complete"):
        return resumed["summary"]
    cfg = gan_config(ctx)
    torch.manual_seed(seed + 1)
    invgen = InvGen(cfg)
    invgen.apply(init_dcgan_weights)
    state = {"step": 0, "epoch": 0, "batch": 0, "elapsed_s": 0.0}
    if resumed is not None:
        invgen.load_state_dict(resumed["nets"]["invgen"]["state_dict"])
        state = {k: resumed[k] for k in state}
    invgen.to(ctx.device).train()
    opt = adam(invgen.parameters(), st.lr, st.beta1)
    if resumed is not None:
        opt.load_state_dict(resumed["optimizers"]["invgen"])
        set_rng_state(resumed["rng"])
    invgen_t = wrap(invgen, ctx.dist, ctx.device)

    positives = positive_indices(ctx)
    images = load_images(ctx.ds.splits["train"], positives, cfg.image_size)
    shown = to_float(images[: min(8, len(images))]).to(ctx.device)

    stereo = ctx.ds.channels == 6

    def step(epoch: int, idx: np.ndarray, step: int, _global_size: int) -> dict:
        x = to_float(augment(images[idx], step_rng(seed, step, 200 + ctx.dist.rank), ctx.cfg.augment, stereo)).to(ctx.device)
        # (1) Reconstruct the view through the frozen generator
        xr = gen(invgen_t(x))
        pixel = (x - xr).abs().mean()
        # (2) ... and match the frozen discriminator's features of it
        with torch.no_grad():
            f_real = dis.features(x)
        feature = (f_real - dis.features(xr)).abs().mean()
        loss = (1 - lam) * pixel + lam * feature
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return {"loss": loss.item(), "pixel_l1": pixel.item(), "feature_l1": feature.item()}

    def epoch_end(epoch: int) -> dict:
        invgen.eval()
        with torch.no_grad():
            ctx.run.save_grid(torch.cat([shown, gen(invgen(shown))]), f"{name}-epoch{epoch:03d}", columns=len(shown))
        invgen.train()
        return {}

    def save(complete: bool = False, summary: dict | None = None) -> None:
        if ctx.dist.is_main:
            save_checkpoint(
                ctx.run.checkpoint(name), stage="invgen", nets={"invgen": ("invgen", unwrap(invgen_t))},
                **ctx.checkpoint_extra(**state, optimizers={"invgen": opt.state_dict()}, rng=rng_state(),
                                       complete=complete, summary=summary, invgen_lambda=lam),
            )
        barrier(ctx.dist)

    stopped_by = train_epochs(ctx, state, desc=name, n=len(positives), batch_size=st.batch_size, epochs=epochs,
                              max_minutes=max_minutes, step_fn=step, save_fn=save, epoch_end_fn=epoch_end)
    summary = {"lambda": lam, "epochs": state["epoch"], "steps": state["step"], "elapsed_s": round(state["elapsed_s"], 1),
               "stopped_by": stopped_by, **validation_metrics(ctx, invgen, gen, dis)}
    save(complete=True, summary=summary)
    return summary


def train_invgen(ctx: Context) -> dict:
    """The lambda sweep, then the chosen lambda on the full schedule."""
    st = ctx.cfg.invgen
    done = ctx.resumable("invgen")
    if done is not None and done.get("complete") and taken_from(done["summary"]):
        return {**done["summary"], "sweep": []}  # taken with the GAN from another run's checkpoint: no sweep here
    gen, dis = load_gan(ctx)
    sweep = [fit_invgen(ctx, f"invgen-sweep{i}", lam, st.sweep_epochs, st.sweep_max_minutes, gen, dis) for i, lam in enumerate(st.lambdas)]
    best = max(sweep, key=lambda r: r["score"])
    write_sweep(ctx, sweep, best["lambda"])
    final = fit_invgen(ctx, "invgen", best["lambda"], st.epochs, st.max_minutes, gen, dis)
    return {**final, "sweep": sweep}


def write_sweep(ctx: Context, sweep: list[dict], chosen: float) -> None:
    keys = ["lambda", "epochs", "steps", "val_pixel_l1", "val_feature_l1", "auc_R", "auc_D", "score"]
    rows = [[r.get(k, "") for k in keys] for r in sweep]
    fmt = lambda v: f"{v:.4f}" if isinstance(v, float) else str(v)  # noqa: E731
    csv_text = ",".join(keys) + "\n" + "".join(",".join(fmt(v) for v in row) + "\n" for row in rows)
    md = ["# InvGen lambda sweep (validation split)", "",
          "score = mean ROC AUC of |I - I'| and |f(I) - f(I')| separating hand-labelled untraversable from traversable frames",
          "(or minus the pixel residual on positives when the validation split lacks one class); higher is better.", "",
          "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    md += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    md += ["", f"chosen lambda: {chosen}"]
    ctx.run.write_text("invgen_sweep.csv", csv_text)
    ctx.run.write_text("invgen_sweep.md", "\n".join(md) + "\n")


def load_invgen(ctx: Context) -> InvGen:
    invgen = build_net(ctx.completed("invgen")["nets"]["invgen"])
    return invgen.to(ctx.device).eval().requires_grad_(False)
