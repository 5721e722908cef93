"""A new run that starts from the GAN and InvGen of a trained checkpoint (`walkaid train all --gan-from CKPT`).

The GAN and InvGen take most of a run's time (about 50 of 70 minutes with the `cpu` preset on
one core); the heads and GONet+T, which read their features, take minutes. A run started from
another run's ``gonet-t.ckpt`` (or ``models/gonet-t.ckpt``) gets that checkpoint's Gen, Dis
and InvGen as its completed ``gan`` and ``invgen`` stages, unchanged, and trains the rest with
its own config on its own dataset: a recipe for the heads is then tried in minutes, with
features that are exactly those of the model it is compared with.

The checkpoint must hold the three networks at the config's sizes, and the dataset must show
them the part of the lens they were trained on (``view``). The dataset may differ (more
buildings for the heads, say); the stages record the GAN's own dataset beside it.
"""

from __future__ import annotations

from pathlib import Path

from walkaid.checkpoint import build_net, load_checkpoint, save_checkpoint
from walkaid.data.fisheye import View
from walkaid.errors import UserError
from walkaid.train.run import Context

NEEDED = ("gen", "invgen", "dis")


def check_source(path: str | Path, ctx: Context) -> dict:
    """The checkpoint's payload, or a UserError naming what does not fit the run."""
    payload = load_checkpoint(path)
    nets = payload.get("nets", {})
    missing = [n for n in NEEDED if n not in nets]
    if missing:
        raise UserError(f"{path}: holds {', '.join(nets) or 'no networks'}; --gan-from needs gen, invgen and dis "
                        "(a run's gonet-t.ckpt or gonet.ckpt, or models/gonet-t.ckpt)")
    theirs = {k: nets["gen"]["config"].get(k) for k in ("image_size", "width", "latent")}
    ours = {"image_size": ctx.cfg.model.image_size, "width": ctx.cfg.model.width, "latent": ctx.cfg.model.latent}
    if theirs != ours:
        raise UserError(f"{path}: its GAN is {_sizes(theirs)}; this run's config asks for {_sizes(ours)} "
                        "(set model: in the config to match)")
    if nets["gen"]["config"].get("channels") != ctx.ds.channels:
        raise UserError(f"{path}: its GAN reads {nets['gen']['config'].get('channels')} channels, the dataset {ctx.ds.path} "
                        f"has {ctx.ds.channels} (use a dataset of the GAN's layout)")
    view, data_view = View.from_meta(payload.get("view")), View.from_meta(ctx.ds.meta.get("view"))
    if view != data_view:
        raise UserError(f"{path}: its GAN saw {view.describe()}, the dataset {ctx.ds.path} shows {data_view.describe()} "
                        "(build the dataset with the same --view-fov / --view-pitch)")
    if payload.get("invgen_lambda") is None:
        raise UserError(f"{path}: records no invgen_lambda (written by an older walkaid); rewrite it with "
                        "`walkaid train all --resume RUN` on the run it came from")
    return payload


def _sizes(sizes: dict) -> str:
    return f"{sizes['image_size']} px, w = {sizes['width']}, latent {sizes['latent']}"


def inherit_gan(ctx: Context, path: str | Path, payload: dict) -> None:
    """Write the run's gan and invgen stages, complete, from the checkpoint at ``path`` (its ``payload``, checked)."""
    nets = {name: build_net(payload["nets"][name]) for name in NEEDED}
    taken = {"taken_from": str(path), "gan_data_fingerprint": payload.get("data_fingerprint"),
             **({"adapt_steps": payload["adapt_steps"]} if "adapt_steps" in payload else {})}  # fine-tuned by walkaid adapt
    extra = ctx.checkpoint_extra(step=0, epoch=0, batch=0, elapsed_s=0.0, complete=True)  # none trained in this run
    theirs = payload.get("stage_steps") or {}  # the steps the nets trained where they came from (None: not recorded)
    save_checkpoint(ctx.run.checkpoint("gan"), stage="gan", nets={"gen": ("gen", nets["gen"]), "dis": ("dis", nets["dis"])},
                    summary={"epochs": 0, "steps": 0, "stopped_by": "taken", **taken}, taken_steps=theirs.get("gan"), **extra)
    lam = payload["invgen_lambda"]
    save_checkpoint(ctx.run.checkpoint("invgen"), stage="invgen", nets={"invgen": ("invgen", nets["invgen"])},
                    summary={"lambda": lam, **taken}, invgen_lambda=lam, taken_steps=theirs.get("invgen"), **extra)
    ctx.run.update_info(gan_from=taken)


def taken_from(summary: dict) -> str | None:
    """Where a stage's networks came from, if they were taken from a checkpoint rather than trained."""
    return summary.get("taken_from")
