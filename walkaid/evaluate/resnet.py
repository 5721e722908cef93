"""A plain-PyTorch ResNet-50 / ResNet-152 whose state-dict keys are torchvision's.

Nothing can be downloaded here, so the ImageNet weights come as a file (``torch.save`` of a
torchvision ``resnet50().state_dict()``); :func:`load_resnet` reads it with
``weights_only=True`` and a strict key match. Only the pooled 2048-d features are used (the
paper's "ResNet features + a linear head"); ``fc`` is loaded but not used.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn
import torch.nn.functional as F

from walkaid.checkpoint import safe_torch_load
from walkaid.errors import UserError

DEPTHS = {50: (3, 4, 6, 3), 152: (3, 8, 36, 3)}
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, c_in: int, width: int, stride: int = 1):
        super().__init__()
        c_out = width * self.expansion
        self.conv1 = nn.Conv2d(c_in, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, c_out, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(c_out)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = None
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        return self.relu(self.bn3(self.conv3(out)) + identity)


class ResNet(nn.Module):
    """torchvision's ResNet (v1.5: stride in the 3x3 conv), the same module names."""

    def __init__(self, depth: int = 50, num_classes: int = 1000):
        super().__init__()
        if depth not in DEPTHS:
            raise ValueError(f"depth must be one of {sorted(DEPTHS)}, got {depth}")
        self.depth = depth
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        c_in = 64
        for i, (blocks, width) in enumerate(zip(DEPTHS[depth], (64, 128, 256, 512))):
            layers = []
            for b in range(blocks):
                layers.append(Bottleneck(c_in, width, stride=2 if (b == 0 and i > 0) else 1))
                c_in = width * Bottleneck.expansion
            setattr(self, f"layer{i + 1}", nn.Sequential(*layers))
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Linear(2048, num_classes)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """ImageNet-normalised RGB (B, 3, H, W) -> pooled features (B, 2048)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))  # (B, 64, H/4, W/4)
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))  # (B, 2048, H/32, W/32)
        return torch.flatten(self.avgpool(x), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.features(x))


def load_resnet(path: str | Path, depth: int) -> ResNet:
    """A ResNet-``depth`` with the weights of a torchvision state-dict file (eval mode, frozen)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such ResNet-{depth} weights file (a torch.save of torchvision's resnet{depth}().state_dict())")
    state = safe_torch_load(path, "state-dict file", f"the weights are a torch.save of torchvision's resnet{depth}().state_dict()")
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise UserError(f"{path}: holds a {type(state).__name__}, not a state dict")
    model = ResNet(depth)
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise UserError(f"{path}: not ResNet-{depth} weights ({str(exc).splitlines()[0][:140]})") from None
    return model.eval().requires_grad_(False)


def imagenet_input(images: torch.Tensor, size: int) -> torch.Tensor:
    """Network input in [-1, 1] (B, 3, S, S) -> ImageNet-normalised (B, 3, size, size)."""
    x = (images + 1) / 2
    if x.shape[-1] != size:
        x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return (x - mean) / std
