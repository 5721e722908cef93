"""Parameter and multiply-add counts, measured on the real modules (not from a formula)."""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from walkaid.nets.gan import GanConfig
from walkaid.nets.gonet import GONetConfig, GONetTConfig, build_gonet, build_gonet_t


def _params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def _macs(fn) -> int:
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        fn()
    return counter.get_total_flops() // 2  # one multiply-add = two FLOPs


def count_params(*, image_size: int, width: int, latent: int = 100, channels: int = 3, features: str = "R+D+F") -> int:
    """Parameters of a GONet+T (every part a model file holds), without counting its multiply-adds."""
    return _params(build_gonet_t(GONetTConfig(image_size=image_size, channels=channels, width=width, features=features,
                                              latent=latent)))


def count_model(arch: str, *, features: str = "R+D+F", image_size: int = 128, width: int = 64,
                channels: int = 3, latent: int = 100) -> dict:
    """Counts for one frame of ``gonet`` or ``gonet-t`` (one ``step``), with a per-part breakdown.

    The discriminator's conv stack runs twice per frame (f(I) and f(I')); its real/fake output
    layer is not used by GONet and is counted in params only.
    """
    GanConfig(image_size, channels, width, latent)  # validates sizes with a clear message
    if arch == "gonet":
        model = build_gonet(GONetConfig(image_size=image_size, channels=channels, width=width, features=features, latent=latent)).eval()
    elif arch == "gonet-t":
        model = build_gonet_t(GONetTConfig(image_size=image_size, channels=channels, width=width, features=features, latent=latent)).eval()
    else:
        raise ValueError(f"arch must be gonet or gonet-t, got {arch!r}")
    x = torch.zeros(1, channels, image_size, image_size)
    if arch == "gonet":
        total = _macs(lambda: model(x))
    else:
        state = model.initial_state()
        total = _macs(lambda: model.step(x, state))
    ex = model.extractor
    parts = {
        "invgen": {"params": _params(ex.invgen), "macs": _macs(lambda: ex.invgen(x))},
        "gen": {"params": _params(ex.gen), "macs": _macs(lambda: ex.gen(torch.zeros(1, latent)))},
        "dis": {"params": _params(ex.dis), "macs": 2 * _macs(lambda: ex.dis.features(x))},
    }
    parts["head"] = {"params": _params(model.head), "macs": total - sum(p["macs"] for p in parts.values())}
    return {
        "arch": arch,
        "features": features,
        "image_size": image_size,
        "channels": channels,
        "width": width,
        "latent": latent,
        "params": _params(model),
        "macs": total,
        "parts": parts,
    }
