"""GONet: features from the GAN, and the heads that turn them into a traversable probability.

Feature extraction (frozen during classifier training):
    z = InvGen(I),  I' = Gen(z),  phi_R = |I - I'|,  phi_D = |f(I) - f(I')|,  phi_F = f(I)
where f is the discriminator's last conv stage. A safe view is reproduced well (small phi_R,
phi_D); an obstacle, a drop or a glass door is not, because the GAN only ever saw safe views.

- ``ClassifierHead`` (GONet): each selected feature -> Linear -> 1 value; concat -> Linear -> sigmoid.
- ``TemporalHead`` (GONet+T): each selected feature -> Linear -> 10 values; concat -> LSTM ->
  Linear -> sigmoid, with an explicit-state ``step`` for the live loop.
- ``GONet`` / ``GONetT`` put a feature extractor and a head together, image in, probability out.
Stereo (6 channels) and RGB-D (4 channels) use the same code with another ``channels``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import nn

from walkaid.nets.gan import Dis, GanConfig, Gen, InvGen

FEATURE_SETS = ("R", "D", "F", "R+D", "D+F", "R+F", "R+D+F")


def parse_features(features: str) -> tuple[str, ...]:
    """'R+D+F' -> ('R', 'D', 'F'), in canonical order; raises ValueError for anything else."""
    parts = tuple(p.strip().upper() for p in features.split("+"))
    canonical = tuple(k for k in ("R", "D", "F") if k in parts)
    if not parts or len(set(parts)) != len(parts) or len(canonical) != len(parts):
        raise ValueError(f"features must be one of {', '.join(FEATURE_SETS)}, got {features!r}")
    return canonical


class Features(NamedTuple):
    residual: torch.Tensor  # phi_R = |I - I'|        (B, n, S, S)
    dis_residual: torch.Tensor  # phi_D = |f(I) - f(I')|  (B, 8w, b, b)
    dis_features: torch.Tensor  # phi_F = f(I)            (B, 8w, b, b)
    generated: torch.Tensor  # I' = Gen(InvGen(I))    (B, n, S, S)


class FeatureExtractor(nn.Module):
    """The Feature Extraction Module of GONet: InvGen, Gen and Dis, used frozen."""

    def __init__(self, gen: Gen, invgen: InvGen, dis: Dis):
        super().__init__()
        if not (gen.cfg == invgen.cfg == dis.cfg):
            raise ValueError(f"Gen, InvGen and Dis settings differ: {gen.cfg}, {invgen.cfg}, {dis.cfg}")
        self.cfg = gen.cfg
        self.gen, self.invgen, self.dis = gen, invgen, dis

    def forward(self, image: torch.Tensor) -> Features:
        generated = self.gen(self.invgen(image))  # (B, n, S, S)
        f_real = self.dis.features(image)  # (B, 8w, b, b)
        f_generated = self.dis.features(generated)  # (B, 8w, b, b)
        return Features(
            residual=(image - generated).abs(),
            dis_residual=(f_real - f_generated).abs(),
            dis_features=f_real,
            generated=generated,
        )


def residual_energies(residual: torch.Tensor) -> torch.Tensor:
    """Mean |I - I'| in the lower half of the view, split into left / centre / right thirds.

    (B, n, S, S) -> (B, 3). The lower half is the floor ahead; where the generator failed to
    reproduce it, the obstacle is. Image left is the wearer's left (the camera looks forward).
    """
    size = residual.shape[-1]
    lower = residual[:, :, size // 2 :, :].mean(dim=(1, 2))  # (B, S): per-column energy
    third = size // 3
    return torch.stack(
        (lower[:, :third].mean(1), lower[:, third : size - third].mean(1), lower[:, size - third :].mean(1)), dim=1
    )


@dataclass(frozen=True, kw_only=True)
class GONetConfig:
    """Settings of a GONet classifier head (the GAN's settings decide the feature sizes)."""

    image_size: int = 128
    channels: int = 3
    width: int = 64
    features: str = "R+D+F"
    latent: int = 100

    @property
    def gan(self) -> GanConfig:
        return GanConfig(self.image_size, self.channels, self.width, self.latent)

    @property
    def feature_keys(self) -> tuple[str, ...]:
        return parse_features(self.features)

    def feature_dims(self) -> dict[str, int]:
        c, s, f = self.channels, self.image_size, self.gan.feature_shape
        return {"R": c * s * s, "D": f[0] * f[1] * f[2], "F": f[0] * f[1] * f[2]}


@dataclass(frozen=True, kw_only=True)
class GONetTConfig(GONetConfig):
    """Settings of a GONet+T temporal head."""

    reduced: int = 10  # each feature is reduced to this many values before the LSTM
    hidden: int = 32  # LSTM hidden size


def _select(features: Features, keys: tuple[str, ...]) -> list[torch.Tensor]:
    chosen = {"R": features.residual, "D": features.dis_residual, "F": features.dis_features}
    return [torch.flatten(chosen[k], 1) for k in keys]


class ClassifierHead(nn.Module):
    """GONet's classifier: phi_R, phi_D, phi_F -> one scalar each -> Linear -> sigmoid."""

    def __init__(self, cfg: GONetConfig):
        super().__init__()
        self.cfg = cfg
        self.keys = cfg.feature_keys
        dims = cfg.feature_dims()
        self.reduce = nn.ModuleList(nn.Linear(dims[k], 1) for k in self.keys)
        self.out = nn.Linear(len(self.keys), 1)

    def forward(self, features: Features) -> torch.Tensor:
        flat = _select(features, self.keys)
        scalars = torch.cat([lin(x) for lin, x in zip(self.reduce, flat)], dim=1)  # (B, k)
        return torch.sigmoid(self.out(scalars)).squeeze(1)  # (B,) traversable probability


LSTMState = tuple[torch.Tensor, torch.Tensor]


class TemporalHead(nn.Module):
    """GONet+T: three Linear layers reduce phi_R, phi_D, phi_F to 10 values each, then an LSTM."""

    def __init__(self, cfg: GONetTConfig):
        super().__init__()
        self.cfg = cfg
        self.keys = cfg.feature_keys
        dims = cfg.feature_dims()
        self.reduce = nn.ModuleList(nn.Linear(dims[k], cfg.reduced) for k in self.keys)
        self.lstm = nn.LSTM(cfg.reduced * len(self.keys), cfg.hidden, batch_first=True)
        self.out = nn.Linear(cfg.hidden, 1)

    def embed(self, features: Features) -> torch.Tensor:
        flat = _select(features, self.keys)
        return torch.cat([lin(x) for lin, x in zip(self.reduce, flat)], dim=1)  # (N, 10k)

    def initial_state(self, batch: int = 1) -> LSTMState:
        zeros = torch.zeros(1, batch, self.cfg.hidden)
        return zeros, zeros.clone()

    def forward_embedded(self, embedded: torch.Tensor, state: LSTMState | None = None) -> tuple[torch.Tensor, LSTMState]:
        """(B, T, 10k) -> probabilities (B, T) and the state after the last step."""
        out, state = self.lstm(embedded, state)  # (B, T, hidden)
        return torch.sigmoid(self.out(out)).squeeze(-1), state

    def step(self, features: Features, state: LSTMState) -> tuple[torch.Tensor, LSTMState]:
        """One frame per batch element: (B,) probability and the new state."""
        p, state = self.forward_embedded(self.embed(features).unsqueeze(1), state)
        return p[:, 0], state


@torch.no_grad()
def merge_temporal_heads(heads: Sequence[TemporalHead]) -> TemporalHead:
    """One TemporalHead whose logit is the mean of the members' logits, exactly.

    K members of ``reduced`` r and ``hidden`` H become one head of K r and K H: each feature's
    reducing layer stacks the members' rows, the LSTM's weights are block-diagonal (member m reads
    only its own embedding values and its own hidden units), and the output layer averages. The
    result is an ordinary TemporalHead, so export, int8 and the live loop need nothing new.
    """
    if not heads:
        raise ValueError("no heads to merge")
    cfg = heads[0].cfg
    if any(h.cfg != cfg for h in heads):
        raise ValueError(f"heads to merge must have the same settings, got {sorted({str(h.cfg) for h in heads})}")
    k, r, hid, nf = len(heads), cfg.reduced, cfg.hidden, len(heads[0].keys)
    merged = TemporalHead(dataclasses.replace(cfg, reduced=k * r, hidden=k * hid))
    for f, lin in enumerate(merged.reduce):
        lin.weight.copy_(torch.cat([h.reduce[f].weight for h in heads]))
        lin.bias.copy_(torch.cat([h.reduce[f].bias for h in heads]))
    lstm = merged.lstm
    for name in ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0"):
        getattr(lstm, name).zero_()
    for m, h in enumerate(heads):
        own_hidden = torch.arange(m * hid, (m + 1) * hid)
        rows = torch.cat([g * k * hid + own_hidden for g in range(4)])  # gates i, f, g, o of member m
        cols = torch.cat([f * k * r + torch.arange(m * r, (m + 1) * r) for f in range(nf)])  # its embedding values
        lstm.weight_ih_l0[rows[:, None], cols] = h.lstm.weight_ih_l0
        lstm.weight_hh_l0[rows[:, None], own_hidden] = h.lstm.weight_hh_l0
        lstm.bias_ih_l0[rows] = h.lstm.bias_ih_l0
        lstm.bias_hh_l0[rows] = h.lstm.bias_hh_l0
    merged.out.weight.copy_(torch.cat([h.out.weight for h in heads], dim=1) / k)
    merged.out.bias.copy_(torch.stack([h.out.bias for h in heads]).mean(0))
    return merged


class GONet(nn.Module):
    """Image in, traversable probability out: feature extraction + classifier head."""

    def __init__(self, extractor: FeatureExtractor, head: ClassifierHead):
        super().__init__()
        self.extractor, self.head = extractor, head

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.head(self.extractor(image))  # (B,)


class GONetT(nn.Module):
    """GONet+T: feature extraction + temporal head.

    ``forward`` takes whole sequences (B, T, n, S, S) for training and evaluation;
    ``step(image, state)`` takes one frame (B, n, S, S) with the LSTM state passed explicitly,
    so the live loop owns it. The two agree.
    """

    def __init__(self, extractor: FeatureExtractor, head: TemporalHead):
        super().__init__()
        self.extractor, self.head = extractor, head

    def initial_state(self, batch: int = 1) -> LSTMState:
        return self.head.initial_state(batch)

    def forward(self, images: torch.Tensor, state: LSTMState | None = None) -> torch.Tensor:
        b, t = images.shape[:2]
        features = self.extractor(images.flatten(0, 1))  # (B*T, ...)
        embedded = self.head.embed(features).view(b, t, -1)  # (B, T, 10k)
        p, _ = self.head.forward_embedded(embedded, state)
        return p  # (B, T)

    def step(self, image: torch.Tensor, state: LSTMState) -> tuple[torch.Tensor, LSTMState]:
        return self.head.step(self.extractor(image), state)


def build_gonet(cfg: GONetConfig) -> GONet:
    """A fresh (untrained) GONet with the GAN its settings imply."""
    g = cfg.gan
    return GONet(FeatureExtractor(Gen(g), InvGen(g), Dis(g)), ClassifierHead(cfg))


def build_gonet_t(cfg: GONetTConfig) -> GONetT:
    """A fresh (untrained) GONet+T with the GAN its settings imply."""
    g = cfg.gan
    return GONetT(FeatureExtractor(Gen(g), InvGen(g), Dis(g)), TemporalHead(cfg))
