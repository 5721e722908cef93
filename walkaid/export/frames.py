"""Frames for int8 calibration and for export verification.

From a dataset (docs/architecture.md): calibration takes positive frames (``auto_positive``)
of ``train``, the traversable views the model sees most, plus as many of the other train
frames (which hold the obstacles): an obstacle drives the residuals and the discriminator's
features far beyond the range positives reach, and positives-only ranges clipped them (on the
tiny test model max |dp| 0.10 against 0.01-0.02 with the mix). Verification takes held-out
frames of ``val`` (else ``test``) in walk order, as sequences, because p depends on the LSTM state.
Without a dataset both come from the model's own generator: Gen(z) for random z looks like
the training views, but is neither held out nor real, so export warns.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from walkaid.errors import UserError

log = logging.getLogger(__name__)

DATASET_FORMAT = "walkaid-dataset/1"


@dataclass
class FrameSet:
    calibration: list[torch.Tensor]  # each (1, n, S, S) in [-1, 1]
    verification: list[list[torch.Tensor]]  # sequences (one per walk) of (1, n, S, S)
    source: str  # where they came from, for the metadata
    fingerprint: str | None = None  # the dataset's, when there is one
    dataset_meta: dict | None = None


def to_tensor(images: np.ndarray, size: int) -> torch.Tensor:
    """uint8 (N, S', S', C) RGB -> float32 (N, C, S, S) in [-1, 1], resized (area) if S' != S, as training
    reads them (stereo per camera) and normalised as the live path does."""
    from walkaid.data.fisheye import resize_area, uint8_to_input

    if images.shape[1] != size or images.shape[2] != size:
        images = np.stack([resize_area(im, size) for im in images])
    return torch.from_numpy(uint8_to_input(images))


def _load_split(data: Path, split: str, name: str) -> np.ndarray:
    path = data / split / name
    try:
        return np.load(path, mmap_mode="r")
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: cannot read ({str(exc)[:100]})") from None


def _spread(indices: np.ndarray, n: int) -> np.ndarray:
    """Up to n of ``indices``, evenly spread (walks are stored in order: this samples many walks)."""
    if indices.size == 0 or n <= 0:
        return indices[:0]
    return np.unique(indices[np.linspace(0, indices.size - 1, min(n, indices.size)).round().astype(int)])


def dataset_frames(data: str | Path, size: int, channels: int, calibration: int = 128, verification: int = 200) -> FrameSet:
    """Calibration frames from DATA/train (half positives), verification sequences from DATA/val or DATA/test."""
    data = Path(data)
    meta_path = data / "dataset.json"
    if not meta_path.is_file():
        raise UserError(f"{data}: not a walkaid dataset (no dataset.json; build one with `walkaid dataset build`)")
    try:
        meta = json.loads(meta_path.read_text())
    except ValueError:
        raise UserError(f"{meta_path}: not valid JSON") from None
    if meta.get("format") != DATASET_FORMAT:
        raise UserError(f"{meta_path}: format {meta.get('format')!r}, expected {DATASET_FORMAT!r}")
    if meta.get("channels") != channels:
        raise UserError(f"{data}: dataset has {meta.get('channels')} channels but the model takes {channels}")
    if isinstance(meta.get("image_size"), int) and meta["image_size"] < size:
        raise UserError(f"{data}: {meta['image_size']} px frames, smaller than the model's {size} px (they would be "
                        "upscaled, which is not what the model sees; calibrate on its own dataset)")

    images = _load_split(data, "train", "images.npy")
    positive = np.flatnonzero(np.asarray(_load_split(data, "train", "auto_positive.npy"), dtype=bool))
    if positive.size == 0:
        raise UserError(f"{data}/train: no auto_positive frames to calibrate on")
    others = np.setdiff1d(np.arange(len(images)), positive)
    pick = np.concatenate([_spread(positive, calibration // 2 if others.size else calibration), _spread(others, calibration // 2)])
    calib = list(to_tensor(np.asarray(images[np.sort(pick)]), size).split(1))
    n_positive = min(positive.size, calibration // 2 if others.size else calibration)

    held_out = next((s for s in ("val", "test") if (data / s / "images.npy").is_file() and len(_load_split(data, s, "images.npy"))), None)
    if held_out is None:
        raise UserError(f"{data}: no val or test frames to verify the export on")
    images = _load_split(data, held_out, "images.npy")
    n = min(verification, len(images))
    walks = np.asarray(_load_split(data, held_out, "walk.npy"))[:n] if (data / held_out / "walk.npy").is_file() else np.zeros(n, int)
    frames = to_tensor(np.asarray(images[:n]), size).split(1)
    sequences: list[list[torch.Tensor]] = []
    for i, frame in enumerate(frames):
        if i == 0 or walks[i] != walks[i - 1]:
            sequences.append([])  # a new walk starts from the initial LSTM state
        sequences[-1].append(frame)
    return FrameSet(calib, sequences, f"dataset {data.name}: {len(calib)} train frames ({n_positive} positives), {n} {held_out} frames",
                    meta.get("fingerprint"), meta)  # fmt: skip


def generated_frames(gen: torch.nn.Module, calibration: int = 32, verification: int = 64, seed: int = 0) -> FrameSet:
    """Frames from the model's own generator (no dataset given): Gen(z), z ~ N(0, 1), seeded."""
    log.warning(
        "no --calibration dataset: calibrating and verifying on frames from the model's own generator; "
        "verify on real held-out frames before shipping"
    )
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        z = torch.randn(calibration + verification, gen.cfg.latent, generator=g)
        frames = gen.eval()(z).clamp(-1, 1).split(1)
    return FrameSet(list(frames[:calibration]), [list(frames[calibration:])],
                    f"generated: {calibration} + {verification} frames of Gen(z), seed {seed}")  # fmt: skip
