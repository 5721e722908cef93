"""Stage 1: the DCGAN, trained on automatically labelled positives (safe views) only.

The generator learns what a traversable view looks like; GONet later measures how badly it
fails to reproduce a view. Adam (lr 2e-4, beta1 0.5), N(0, 0.02) initialisation,
BCE-with-logits, as in the DCGAN paper, with two guards against a discriminator that wins at
once (on fisheye views it tells the generator's grey noise from the black-rimmed lens in a few
dozen steps, after which the generator learns nothing): one-sided label smoothing
(``gan.real_label``) and instance noise on its inputs, fading out (``gan.instance_noise``).
A fixed noise batch gives one sample grid per epoch
(RUN/samples/gan-epochNNN.png): look at them.

The real views are mirrored and their exposure changed (``augment``; the generator should
learn corridors, not one building's lighting). When training ends, the discriminator's
BatchNorm statistics are recomputed on the real positives (``gan.dis_stats_on_real``): in
training each step normalises one real and two generated batches, so the running statistics
are mostly those of generated views, while GONet takes its features from real ones.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from walkaid.checkpoint import build_net, save_checkpoint
from walkaid.errors import UserError
from walkaid.nets import Dis, GanConfig, Gen, init_dcgan_weights
from walkaid.train.augment import augment, step_rng
from walkaid.train.data import load_images, to_float
from walkaid.train.distributed import barrier, unwrap, wrap
from walkaid.train.loop import rng_state, set_rng_state, step_generator, train_epochs
from walkaid.train.run import Context


def gan_config(ctx: Context) -> GanConfig:
    m = ctx.cfg.model
    return GanConfig(m.image_size, ctx.ds.channels, m.width, m.latent)


def adam(params, lr: float, beta1: float) -> torch.optim.Adam:
    return torch.optim.Adam(params, lr=lr, betas=(beta1, 0.999))


def recompute_batchnorm_statistics(net: nn.Module, images: torch.Tensor, device, batch_size: int = 64) -> None:
    """Replace every BatchNorm's running mean and variance by their average over ``images`` (uint8)."""
    norms = [m for m in net.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    if not norms or not len(images):
        return
    momenta = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over the batches below
    was_training = net.training
    net.train()
    with torch.no_grad():
        for start in range(0, len(images), batch_size):
            net(to_float(images[start : start + batch_size]).to(device))
    for m, momentum in zip(norms, momenta):
        m.momentum = momentum
    net.train(was_training)


def gan_augmentation(ctx: Context):
    """The GAN's share of the augmentation: mirror, exposure and colour cast (blur, noise and JPEG are InvGen's)."""
    return ctx.cfg.augment.model_copy(update={"blur_sigma_px": 0.0, "noise_grey_levels": 0.0, "jpeg_p": 0.0})


def positive_indices(ctx: Context, split: str = "train") -> np.ndarray:
    positives = np.flatnonzero(ctx.ds.splits[split].auto_positive)
    if split == "train" and len(positives) < 2:
        raise UserError(f"{ctx.ds.path}: the train split has {len(positives)} auto_positive frames; the GAN needs traversable examples (check the annotation speed rule)")
    return positives


def train_gan(ctx: Context) -> dict:
    """Train (or resume, or skip when complete) the GAN; returns the stage summary."""
    st, seed = ctx.cfg.gan, ctx.cfg.seed
    resumed = ctx.resumable("gan")
    if resumed is not None and resumed.get("complete"):
        return resumed["summary"]

    cfg = gan_config(ctx)
    torch.manual_seed(seed)
    gen, dis = Gen(cfg), Dis(cfg)
    gen.apply(init_dcgan_weights)
    dis.apply(init_dcgan_weights)
    state = {"step": 0, "epoch": 0, "batch": 0, "elapsed_s": 0.0}
    if resumed is not None:
        gen.load_state_dict(resumed["nets"]["gen"]["state_dict"])
        dis.load_state_dict(resumed["nets"]["dis"]["state_dict"])
        state = {k: resumed[k] for k in state}
    gen.to(ctx.device).train()
    dis.to(ctx.device).train()
    opt_g, opt_d = adam(gen.parameters(), st.lr, st.beta1), adam(dis.parameters(), st.lr, st.beta1)
    if resumed is not None:
        opt_g.load_state_dict(resumed["optimizers"]["gen"])
        opt_d.load_state_dict(resumed["optimizers"]["dis"])
        set_rng_state(resumed["rng"])
    gen_t, dis_t = wrap(gen, ctx.dist, ctx.device), wrap(dis, ctx.dist, ctx.device)

    positives = positive_indices(ctx)
    images = load_images(ctx.ds.splits["train"], positives, cfg.image_size)  # uint8 (P, C, S, S)
    fixed_noise = torch.randn(st.grid_size, cfg.latent, generator=step_generator(seed, 0, salt=1)).to(ctx.device)
    bce = nn.BCEWithLogitsLoss()

    def instance_noise(step: int) -> float:
        return st.instance_noise * max(0.0, 1.0 - step / st.instance_noise_steps)
    aug, stereo = gan_augmentation(ctx), ctx.ds.channels == 6

    def step(epoch: int, idx: np.ndarray, step: int, _global_size: int) -> dict:
        real = to_float(augment(images[idx], step_rng(seed, step, 100 + ctx.dist.rank), aug, stereo)).to(ctx.device)
        z = torch.randn(len(idx), cfg.latent, generator=step_generator(seed, step, salt=ctx.dist.rank)).to(ctx.device)
        ones, zeros = torch.ones(len(idx), device=ctx.device), torch.zeros(len(idx), device=ctx.device)

        noise = instance_noise(step)
        gen_noise = step_generator(seed, step, salt=50 + ctx.dist.rank)

        def seen(x: torch.Tensor) -> torch.Tensor:  # what the discriminator sees
            return x + noise * torch.randn(x.shape, generator=gen_noise).to(x.device) if noise > 0 else x

        # (1) Discriminator: real views -> real_label, generated views -> 0
        fake = gen_t(z)
        logit_real, logit_fake = dis_t(seen(real)), dis_t(seen(fake.detach()))
        loss_d = bce(logit_real, st.real_label * ones) + bce(logit_fake, zeros)
        opt_d.zero_grad(set_to_none=True)
        loss_d.backward()
        opt_d.step()

        # (2) Generator: make the discriminator call generated views real
        loss_g = bce(dis_t(seen(fake)), ones)
        opt_g.zero_grad(set_to_none=True)
        loss_g.backward()
        opt_g.step()
        return {"loss_d": loss_d.item(), "loss_g": loss_g.item(),
                "d_real": torch.sigmoid(logit_real).mean().item(), "d_fake": torch.sigmoid(logit_fake).mean().item()}

    def epoch_end(epoch: int) -> dict:
        gen.eval()
        with torch.no_grad():
            ctx.run.save_grid(gen(fixed_noise), f"gan-epoch{epoch:03d}")
        gen.train()
        return {}

    def save(complete: bool = False, summary: dict | None = None) -> None:
        if ctx.dist.is_main:
            save_checkpoint(
                ctx.run.checkpoint("gan"), stage="gan", nets={"gen": ("gen", unwrap(gen_t)), "dis": ("dis", unwrap(dis_t))},
                **ctx.checkpoint_extra(**state, optimizers={"gen": opt_g.state_dict(), "dis": opt_d.state_dict()},
                                       rng=rng_state(), complete=complete, summary=summary),
            )
        barrier(ctx.dist)

    stopped_by = train_epochs(ctx, state, desc="gan", n=len(positives), batch_size=st.batch_size, epochs=st.epochs,
                              max_minutes=st.max_minutes, step_fn=step, save_fn=save, epoch_end_fn=epoch_end)
    if st.dis_stats_on_real:
        recompute_batchnorm_statistics(unwrap(dis_t), images, ctx.device)
    summary = {"positives": int(len(positives)), "epochs": state["epoch"], "steps": state["step"],
               "elapsed_s": round(state["elapsed_s"], 1), "stopped_by": stopped_by,
               "dis_stats_on_real": st.dis_stats_on_real}
    save(complete=True, summary=summary)
    return summary


def load_gan(ctx: Context) -> tuple[Gen, Dis]:
    """The trained generator and discriminator, frozen and in eval mode."""
    nets = ctx.completed("gan")["nets"]
    gen, dis = build_net(nets["gen"]), build_net(nets["dis"])
    for net in (gen, dis):
        net.to(ctx.device).eval().requires_grad_(False)
    return gen, dis
