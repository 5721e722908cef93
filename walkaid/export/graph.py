"""The deployed GONet+T graph: the trained nets rearranged for one-frame inference and int8.

``StepModel`` computes exactly what ``GONetT.step`` computes, plus the residual energies and
the generated image, with the layers in the form quantization needs:

- BatchNorm folded into the preceding Conv2d / Linear (eval-mode fusion);
- each ConvTranspose2d(k4, s2, p1) rewritten as Conv2d + phase interleave (``subpixel``);
- QuantStub / DeQuantStub around the convolution stacks, so the float model is the one that
  is fused, prepared, calibrated and converted (``quantize``), and stays runnable as fp32;
- the discriminator runs once on the pair (I, I') as a batch of two.

It is built from the checkpoint's modules and never changes them (they are deep-copied).
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.ao.quantization import DeQuantStub, QuantStub
from torch.nn.utils.fusion import fuse_conv_bn_eval, fuse_linear_bn_eval

from walkaid.export.subpixel import PhaseInterleave, subpixel_conv
from walkaid.nets import Dis, Gen, InvGen, TemporalHead, residual_energies


def _folded_down_stack(down: nn.Sequential) -> nn.Sequential:
    """Conv2d [BatchNorm2d] LeakyReLU ... -> Conv2d(with BN folded) LeakyReLU ..."""
    layers: list[nn.Module] = []
    modules = list(down)
    i = 0
    while i < len(modules):
        m = modules[i]
        if isinstance(m, nn.Conv2d):
            if i + 1 < len(modules) and isinstance(modules[i + 1], nn.BatchNorm2d):
                m = fuse_conv_bn_eval(m, modules[i + 1])
                i += 1
            layers.append(copy.deepcopy(m))
        elif isinstance(m, nn.LeakyReLU):
            layers.append(nn.LeakyReLU(m.negative_slope))
        else:
            raise ValueError(f"unexpected layer in a down stack: {m}")
        i += 1
    return nn.Sequential(*layers)


class _UpStage(nn.Module):
    """Sub-pixel Conv2d (+ ReLU) then the phase interleave: one ConvTranspose2d stage."""

    def __init__(self, conv: nn.Conv2d, relu: bool):
        super().__init__()
        self.conv = conv
        self.relu = nn.ReLU() if relu else nn.Identity()
        self.interleave = PhaseInterleave()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.interleave(self.relu(self.conv(x)))


def _folded_up_stack(up: nn.Sequential) -> nn.Sequential:
    """ConvTranspose2d BatchNorm2d ReLU ... ConvTranspose2d Tanh -> _UpStage ... (tanh stays outside)."""
    stages: list[nn.Module] = []
    modules = list(up)
    i = 0
    while i < len(modules):
        m = modules[i]
        if isinstance(m, nn.ConvTranspose2d):
            if i + 1 < len(modules) and isinstance(modules[i + 1], nn.BatchNorm2d):
                m = fuse_conv_bn_eval(m, modules[i + 1], transpose=True)
                i += 1
            relu = i + 1 < len(modules) and isinstance(modules[i + 1], nn.ReLU)
            i += 1 if relu else 0
            stages.append(_UpStage(subpixel_conv(m), relu))
        elif isinstance(m, nn.Tanh) and i == len(modules) - 1:
            pass
        else:
            raise ValueError(f"unexpected layer in the generator: {m}")
        i += 1
    return nn.Sequential(*stages)


class StepModel(nn.Module):
    """One frame of GONet+T: (x, h, c) -> (p, h, c, energies, generated). See docs/architecture.md."""

    def __init__(self, gen: Gen, invgen: InvGen, dis: Dis, temporal: TemporalHead):
        super().__init__()
        if not (gen.cfg == invgen.cfg == dis.cfg == temporal.cfg.gan):
            raise ValueError(f"the nets' settings differ: {gen.cfg}, {invgen.cfg}, {dis.cfg}, {temporal.cfg}")
        for net in (gen, invgen, dis, temporal):
            if net.training:
                raise ValueError("export needs the nets in eval mode (BatchNorm folding uses running statistics)")
        cfg = temporal.cfg
        self.width, self.base, self.hidden = cfg.width, cfg.gan.base, cfg.hidden
        self.use_r, self.use_d, self.use_f = ("R" in cfg.feature_keys), ("D" in cfg.feature_keys), ("F" in cfg.feature_keys)

        # InvGen: image -> z (conv stack and Linear quantized together)
        self.quant_image = QuantStub()
        self.invgen_down = _folded_down_stack(invgen.down)  # (1, 8w, b, b)
        self.to_latent = copy.deepcopy(invgen.to_latent)  # (1, latent)
        # Gen: z -> I'
        linear, bn = gen.project[0], gen.project[1]
        self.project = nn.Sequential(fuse_linear_bn_eval(linear, bn), nn.ReLU())  # (1, 8w b b)
        self.gen_up = _folded_up_stack(gen.up)  # (1, n, S, S) before tanh
        self.dequant_generated = DeQuantStub()
        # Dis features of (I, I') as one batch of two
        self.quant_pair = QuantStub()
        self.dis_down = _folded_down_stack(dis.down)  # (2, 8w, b, b)
        self.dequant_features = DeQuantStub()
        # temporal head, float
        self.reduce = copy.deepcopy(temporal.reduce)
        self.lstm = copy.deepcopy(temporal.lstm)
        self.out = copy.deepcopy(temporal.out)
        self.eval()

    @torch.jit.export
    def initial_state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """LSTM (h, c), each (1, 1, hidden), for the first frame of a walk."""
        return torch.zeros(1, 1, self.hidden), torch.zeros(1, 1, self.hidden)

    @torch.jit.export
    def step(
        self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """x (1, n, S, S) in [-1, 1] and the LSTM state -> p (1,), h, c, energies (1, 3), I' (1, n, S, S)."""
        residual, dis_residual, dis_features, generated = self.features(x)
        embedded = self.embed(residual, dis_residual, dis_features).unsqueeze(1)  # (1, 1, 10k)
        out, (h, c) = self.lstm(embedded, (h, c))  # (1, 1, hidden)
        p = torch.sigmoid(self.out(out[:, 0])).reshape(-1)  # (1,)
        return p, h, c, residual_energies(residual), generated

    @torch.jit.export
    def embed(self, residual: torch.Tensor, dis_residual: torch.Tensor, dis_features: torch.Tensor) -> torch.Tensor:
        """The selected features through the head's reduce Linears: (B, 10k), k features in R, D, F order."""
        chosen: list[torch.Tensor] = []
        if self.use_r:
            chosen.append(residual)
        if self.use_d:
            chosen.append(dis_residual)
        if self.use_f:
            chosen.append(dis_features)
        parts: list[torch.Tensor] = []
        for i, lin in enumerate(self.reduce):
            parts.append(lin(torch.flatten(chosen[i], 1)))
        return torch.cat(parts, 1)

    @torch.jit.export
    def features(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """x (B, n, S, S) -> phi_R (B, n, S, S), phi_D, phi_F (B, 8w, b, b), I' (B, n, S, S), as ``nets.Features``."""
        batch = x.shape[0]
        code = self.invgen_down(self.quant_image(x))  # (B, 8w, b, b)
        z = self.to_latent(torch.flatten(code, 1))  # (B, latent)
        grid = self.project(z).reshape(batch, 8 * self.width, self.base, self.base)  # (B, 8w, b, b)
        generated = torch.tanh(self.dequant_generated(self.gen_up(grid)))  # (B, n, S, S)
        pair = self.dequant_features(self.dis_down(self.quant_pair(torch.cat([x, generated], 0))))  # (2B, 8w, b, b)
        f_real, f_generated = pair[:batch], pair[batch:]
        return (x - generated).abs(), (f_real - f_generated).abs(), f_real, generated

    def forward(
        self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.step(x, h, c)


def build_step_model(nets: dict[str, nn.Module]) -> StepModel:
    """The float StepModel of a GONet+T checkpoint's nets ({"gen", "invgen", "dis", "temporal"})."""
    missing = {"gen", "invgen", "dis", "temporal"} - set(nets)
    if missing:
        raise ValueError(f"a GONet+T export needs nets gen, invgen, dis, temporal; missing {', '.join(sorted(missing))}")
    return StepModel(nets["gen"], nets["invgen"], nets["dis"], nets["temporal"])
