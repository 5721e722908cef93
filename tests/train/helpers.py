"""A tiny synthetic dataset in the documented format (docs/architecture.md, "Dataset").

Traversable views are smooth floor-like gradients (a lighter floor below a darker wall, a
random tint); untraversable views add a dark blob on the floor that grows as the walker
approaches it. Each walk is safe, then an obstacle for a stretch, then safe again.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def _frame(rng: np.random.Generator, size: int, blob: float | None, tint: np.ndarray) -> np.ndarray:
    y = np.linspace(0, 1, size)[:, None, None]
    floor = 60 + 120 * y + 10 * np.linspace(-1, 1, size)[None, :, None]
    img = np.broadcast_to(floor, (size, size, 1)) * tint[None, None, :]
    if blob is not None:
        cy, cx = size * (0.6 + 0.15 * blob), size * rng.uniform(0.3, 0.7)
        r = size * (0.12 + 0.15 * blob)
        yy, xx = np.mgrid[:size, :size]
        img = np.where(((yy - cy) ** 2 + (xx - cx) ** 2 < r * r)[..., None], np.array([200.0, 30.0, 30.0]), img)
    return np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)


def make_dataset(root: str | Path, *, size: int = 32, channels: int = 3, walks: dict | None = None,
                 frames_per_walk: int = 40, hand_fraction: dict | None = None, seed: int = 0) -> Path:
    """Write DIR/dataset.json and DIR/{train,val,test}/*.npy; returns DIR."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    walks = walks or {"train": 5, "val": 2, "test": 2}
    hand_fraction = hand_fraction or {"train": 0.4, "val": 0.7, "test": 0.7}
    walk_names, counts, walk_id = [], {}, 0
    for split, n_walks in walks.items():
        arrays = {k: [] for k in ("images", "auto_positive", "hand_label", "truth", "walk", "frame", "t_s")}
        for _ in range(n_walks):
            start = int(rng.integers(frames_per_walk // 5, frames_per_walk // 2))
            length = int(rng.integers(frames_per_walk // 5, frames_per_walk // 3))
            tint = rng.uniform(0.8, 1.2, 3)
            for f in range(frames_per_walk):
                hazard = start <= f < start + length
                blob = (f - start) / max(1, length - 1) if hazard else None
                img = _frame(rng, size, blob, tint)
                if channels == 6:
                    img = np.concatenate([img, np.roll(img, 2, axis=1)], axis=-1)
                safe = not hazard
                arrays["images"].append(img)
                arrays["truth"].append(int(safe))
                arrays["auto_positive"].append(safe and rng.random() < 0.6)
                arrays["hand_label"].append(int(safe) if rng.random() < hand_fraction[split] else -1)
                arrays["walk"].append(walk_id)
                arrays["frame"].append(f)
                arrays["t_s"].append(f / 3.0)
            walk_names.append(f"walk-{walk_id:03d}")
            walk_id += 1
        out = root / split
        out.mkdir(parents=True, exist_ok=True)
        dtypes = {"images": np.uint8, "auto_positive": bool, "hand_label": np.int8, "truth": np.int8,
                  "walk": np.int32, "frame": np.int32, "t_s": np.float32}
        for key, values in arrays.items():
            np.save(out / f"{key}.npy", np.asarray(values, dtypes[key]))
        counts[split] = {"frames": len(arrays["images"])}
    from walkaid.data.dataset import fingerprint as dataset_fingerprint

    fingerprint = dataset_fingerprint(root)  # as `walkaid dataset build` records it
    meta = {"format": "walkaid-dataset/1", "image_size": size, "channels": channels,
            "layout": "stereo" if channels == 6 else "mono", "fingerprint": fingerprint, "splits": counts,
            "buildings": {}, "walks": walk_names, "annotation": {"synthetic": True}}
    (root / "dataset.json").write_text(json.dumps(meta, indent=2))
    return root


def tiny_context(run_dir, data_dir, overrides: dict | None = None, run_class=None):
    """A stage Context on the tiny preset (plus ``overrides``), CPU, no progress bars."""
    import torch

    from walkaid.train.config import PRESETS, TrainConfig, _merge
    from walkaid.train.data import open_dataset
    from walkaid.train.run import Context, Run

    cfg = TrainConfig.model_validate(_merge(PRESETS["tiny"], overrides or {}))
    ds = open_dataset(data_dir)
    run_dir = Path(run_dir)
    if not (run_dir / "run.json").is_file():
        Run.create(run_dir, cfg, ds, "cpu")
    return Context((run_class or Run)(run_dir), cfg, ds, torch.device("cpu"), progress=False)


def interrupting_run(stop_at_step: int):
    """A Run whose log() requests a stop (as SIGTERM would) once ``stop_at_step`` is logged."""
    from walkaid.train.loop import STOP
    from walkaid.train.run import Run

    class InterruptingRun(Run):
        def log(self, stage: str, row: dict) -> None:
            super().log(stage, row)
            if row.get("step") == stop_at_step:
                STOP.requested = True

    return InterruptingRun


def read_log(path) -> list[dict]:
    import csv

    with open(path) as f:
        return list(csv.DictReader(f))


def same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(__import__("torch").equal(a[k], b[k]) for k in a)
