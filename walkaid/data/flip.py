"""The left-right flip: the one augmentation that keeps traversability (what is ahead stays ahead)."""

from __future__ import annotations

import numpy as np


def flip_horizontal(images, stereo: bool = False, channel_axis: int = -1, width_axis: int | None = None):
    """Mirror images left-right: the one augmentation that keeps traversability.

    Works on numpy arrays or torch tensors, NHWC (the dataset's ``images``, default) or NCHW
    (``channel_axis=-3``; width is then the last axis). For stereo (6 channels: left RGB,
    right RGB) mirroring the world also swaps the cameras: the new left image is the mirrored
    right one.
    """
    ndim = images.ndim
    channel_axis %= ndim
    if width_axis is None:
        width_axis = ndim - 2 if channel_axis == ndim - 1 else ndim - 1
    if hasattr(images, "detach"):  # torch
        import torch

        flipped = torch.flip(images, dims=(width_axis,))
        if stereo:
            left, right = torch.split(flipped, 3, dim=channel_axis)
            flipped = torch.cat([right, left], dim=channel_axis)
        return flipped
    flipped = np.flip(images, axis=width_axis)
    if stereo:
        left, right = np.split(flipped, 2, axis=channel_axis)
        flipped = np.concatenate([right, left], axis=channel_axis)
    return np.ascontiguousarray(flipped)
