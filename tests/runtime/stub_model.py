"""A tiny stand-in for an exported GONet+T, with the exact TorchScript interface.

Not a trained network, nor GONet+T's architecture: it scripts in a second, where
``walkaid export --untrained`` takes minutes, so the runtime tests can run the real loading
path (docs/architecture.md, "Exported model"). ``write_stub_model(path)`` saves one; the
``stub`` fixture (conftest.py) is a saved 32 px one.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Tuple

import torch
from torch import Tensor, nn

from walkaid.modelfile import FORMAT, META_NAME


class StubGONetT(nn.Module):
    """conv "generator" -> residual energies; pooled features -> LSTM cell -> p."""

    def __init__(self, channels: int = 3, hidden: int = 16):
        super().__init__()
        self.hidden = hidden
        self.generator = nn.Conv2d(channels, channels, 3, padding=1)
        self.features = nn.Sequential(nn.Conv2d(channels, 8, 4, stride=4), nn.ReLU(), nn.AdaptiveAvgPool2d(4))
        self.lstm = nn.LSTM(8 * 16, hidden, batch_first=True)
        self.head = nn.Linear(hidden, 1)

    @torch.jit.export
    def initial_state(self) -> Tuple[Tensor, Tensor]:
        return torch.zeros(1, 1, self.hidden), torch.zeros(1, 1, self.hidden)

    @torch.jit.export
    def step(self, x: Tensor, h: Tensor, c: Tensor) -> Tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        generated = torch.tanh(self.generator(x))  # (1, C, S, S)
        residual = (x - generated).abs().mean(dim=1)[0]  # (S, S)
        size = residual.shape[1]
        lower = residual[residual.shape[0] // 2:]  # (S/2, S)
        third = size // 3
        energies = torch.stack([lower[:, :third].mean(), lower[:, third:size - third].mean(), lower[:, size - third:].mean()])
        out, (h, c) = self.lstm(self.features(x).flatten(1).unsqueeze(1), (h, c))  # (1, 1, hidden)
        p = torch.sigmoid(self.head(out[:, 0])).reshape(1)
        return p, h, c, energies.reshape(1, 3), generated

    def forward(self, x: Tensor) -> Tensor:
        h, c = self.initial_state()
        return self.step(x, h, c)[0]


def write_stub_model(path: str | Path, input_size: int = 128, channels: int = 3, seed: int = 0, **metadata) -> Path:
    """Script a seeded stub and save it with its ``walkaid.json``; returns the path."""
    torch.manual_seed(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        module = torch.jit.script(StubGONetT(channels).eval())
    info = {"format": FORMAT, "image_size": input_size, "channels": channels, "layout": "mono",
            "precision": "fp32", "quantized_engine": None, "thresholds": {}, "untrained": True, "stub": True, **metadata}
    path = Path(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.save(module, str(path), _extra_files={META_NAME: json.dumps(info)})
    return path
