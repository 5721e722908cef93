"""The frozen features phi_R, phi_D, phi_F of every frame, computed once per split.

After stage 2 the feature extractor (InvGen, Gen, Dis) never changes, so the heads (GONet's
classifier, GONet+T's temporal head) train on stored features: seconds instead of hours.
They are kept as float16 memmaps in RUN/cache/features-SPLIT/{R,D,F}.npy, (N, dim) each,
in the split's frame order; deleting the cache only costs the time to recompute it.

With ``augment.feature_copies`` = K > 0 the train split also gets K augmented copies
(features-train-aug1 ... augK: each walk mirrored or not and re-exposed as a whole, each frame
blurred, noised and JPEG-compressed on its own; walkaid/train/augment.py). ``train_stores``
stacks them after the original frames for the heads and GONet+T to train on.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from walkaid.nets import FeatureExtractor, Features
from walkaid.train.augment import augment_walk
from walkaid.train.data import load_images, to_float
from walkaid.train.distributed import barrier
from walkaid.train.loop import STOP, stop_if_requested
from walkaid.train.run import Context

KEYS = ("R", "D", "F")


class FeatureStore:
    """Read access to one split's stored features."""

    def __init__(self, folder: Path):
        self.arrays = {k: np.load(folder / f"{k}.npy", mmap_mode="r") for k in KEYS}

    def __len__(self) -> int:
        return len(self.arrays["R"])

    def get(self, idx: np.ndarray, keys: tuple[str, ...] = KEYS, device: torch.device | str = "cpu") -> Features:
        """Features of the frames ``idx`` as float32 (n, dim) tensors (unselected ones None)."""
        order = np.argsort(idx)
        inverse = np.argsort(order)
        out = {}
        for k in keys:
            rows = np.asarray(self.arrays[k][np.asarray(idx)[order]])[inverse]
            out[k] = torch.from_numpy(rows.astype(np.float32)).to(device)
        return Features(out.get("R"), out.get("D"), out.get("F"), None)


class StackedStores:
    """Stores of the same frames (the train split, then its augmented copies) as one: index copy * n + i."""

    def __init__(self, stores: list[FeatureStore]):
        self.stores, self.frames = stores, len(stores[0])

    def __len__(self) -> int:
        return self.frames * len(self.stores)

    def get(self, idx: np.ndarray, keys: tuple[str, ...] = KEYS, device: torch.device | str = "cpu") -> Features:
        copy, local = np.divmod(np.asarray(idx), self.frames)
        out = {}
        for c in np.unique(copy):
            at = np.flatnonzero(copy == c)
            part = self.stores[c].get(local[at], keys, device)
            for k, t in zip(KEYS, part[:3]):
                if t is not None:
                    out.setdefault(k, torch.empty(len(copy), t.shape[1], device=t.device))[torch.from_numpy(at).to(t.device)] = t
        return Features(out.get("R"), out.get("D"), out.get("F"), None)


def feature_stores(ctx: Context, extractor: FeatureExtractor) -> dict[str, FeatureStore]:
    """The stores of every split and of the train split's augmented copies, computing those not yet cached."""
    stores = {}
    jobs = [(name, split, 0) for name, split in ctx.ds.splits.items()]
    jobs += [(f"train-aug{k}", ctx.ds.splits["train"], k) for k in range(1, ctx.cfg.augment.feature_copies + 1)]
    for name, split, copy in jobs:
        folder = ctx.run.path / "cache" / f"features-{name}"
        if ctx.dist.is_main and not (folder / "done.json").is_file():
            _compute(ctx, extractor, split, copy, folder, name)
        barrier(ctx.dist)
        # every rank stops together (the others wait at the barrier while the main one computes)
        stop_if_requested(ctx.dist, f"features {name}", "the stores already computed are kept, this one is computed "
                                                       "again on resume")
        stores[name] = FeatureStore(folder)
    return stores


def train_stores(ctx: Context, stores: dict[str, FeatureStore]) -> StackedStores:
    """The train split and its augmented copies, stacked (index copy * len(train) + frame)."""
    return StackedStores([stores["train"]] + [stores[f"train-aug{k}"] for k in range(1, ctx.cfg.augment.feature_copies + 1)])


def _compute(ctx: Context, extractor: FeatureExtractor, split, copy: int, folder: Path, name: str) -> None:
    from tqdm import tqdm

    folder.mkdir(parents=True, exist_ok=True)
    size, n = ctx.cfg.model.image_size, len(split)
    c, s, f = extractor.cfg.channels, extractor.cfg.image_size, extractor.cfg.feature_shape
    dims = {"R": c * s * s, "D": f[0] * f[1] * f[2], "F": f[0] * f[1] * f[2]}
    arrays = {k: np.lib.format.open_memmap(folder / f"{k}.npy", "w+", np.float16, (n, dims[k])) for k in KEYS}
    extractor.eval()
    with torch.no_grad():
        for start in tqdm(range(0, n, 64), desc=f"features {name}", unit="batch", disable=not ctx.progress, dynamic_ncols=True):
            idx = np.arange(start, min(n, start + 64))
            images = load_images(split, idx, size)
            if copy:
                images = augment_walk(images, np.asarray(split.walk)[idx], np.asarray(split.frame)[idx], copy,
                                      ctx.cfg.seed, ctx.cfg.augment, stereo=c == 6)
            feats = extractor(to_float(images).to(ctx.device))
            for k, t in zip(KEYS, (feats.residual, feats.dis_residual, feats.dis_features)):
                arrays[k][start : start + len(idx)] = torch.flatten(t, 1).cpu().numpy().astype(np.float16)
            if STOP.requested:  # minutes of work per store at the cpu preset: a stop must not wait for them
                return  # no done.json: computed again on resume
    for a in arrays.values():
        a.flush()
    (folder / "done.json").write_text(json.dumps({"frames": n, "dims": dims, "augmented_copy": copy}) + "\n")


def run_feature_stores(ctx: Context) -> dict[str, FeatureStore]:
    """The feature stores of the run's trained (frozen) InvGen, Gen and Dis."""
    from walkaid.train.gan import load_gan
    from walkaid.train.invgen import load_invgen

    gen, dis = load_gan(ctx)
    return feature_stores(ctx, FeatureExtractor(gen, load_invgen(ctx), dis))
