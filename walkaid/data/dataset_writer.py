"""Writing a dataset folder: each part streamed once into preallocated memmaps, then dataset.json.

Memory stays flat however long the walks are (``np.lib.format.open_memmap``), and
``dataset.json`` is written last, atomically: a folder without it is an unfinished build.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from walkaid.data.dataset import ARRAY_DTYPES, DATASET_FORMAT, SPLITS, fingerprint
from walkaid.errors import UserError
from walkaid.outdir import atomic_write_text, check_writable_dir, make_dir, require_empty_dir


@dataclass
class Part:
    """A run of consecutive rows from one walk (or one image folder) for one split."""

    walk_index: int
    auto_positive: np.ndarray  # bool (n,)
    hand_label: np.ndarray  # int8 (n,)
    truth: np.ndarray  # int8 (n,)
    frame: np.ndarray  # int32 (n,)
    t_s: np.ndarray  # float32 (n,)
    images: Callable[[], Iterator[np.ndarray]]  # yields uint8 (S, S, C) RGB, n of them
    depth: Callable[[], Iterator[np.ndarray]] | None = None  # yields float (S, S)
    hazard: np.ndarray | None = None  # int8 (n,): index into the dataset's hazard_types, -1 none

    def __len__(self) -> int:
        return len(self.frame)


SIZE_RANGE_PX = (8, 512)  # a dataset's image side: the paper's is 128


def check_size(size: int) -> None:
    """A dataset's image side in pixels, or one line saying what is allowed."""
    if not SIZE_RANGE_PX[0] <= size <= SIZE_RANGE_PX[1]:
        raise UserError(f"--size must be {SIZE_RANGE_PX[0]} to {SIZE_RANGE_PX[1]} px, got {size}")


def check_out_dir(out_dir: Path) -> None:
    """Refuse an output folder that holds something: a dataset is never written over."""
    require_empty_dir(out_dir, "pick a new --out; nothing is overwritten")
    check_writable_dir(out_dir)


def _counts(auto_positive: np.ndarray, hand: np.ndarray, truth: np.ndarray) -> dict[str, int]:
    return {
        "frames": int(len(hand)),
        "auto_positive": int(auto_positive.sum()),
        "hand_positive": int((hand == 1).sum()),
        "hand_negative": int((hand == 0).sum()),
        "unlabelled": int((~auto_positive & (hand < 0)).sum()),
        "auto_positive_truth_blocked": int((auto_positive & (truth == 0)).sum()),
        "truth_positive": int((truth == 1).sum()),
        "truth_negative": int((truth == 0).sum()),
    }


def write_dataset(
    out_dir: Path,
    parts: dict[str, list[Part]],
    *,
    size: int,
    channels: int,
    layout: str,
    with_depth: bool,
    meta: dict,
    progress: bool,
) -> dict:
    """Stream every part into preallocated memmaps, then fingerprint and write dataset.json.

    A failure part way (an unreadable image, Ctrl-C) removes what was written, so the same
    command can be run again; the folder was missing or empty before (:func:`check_out_dir`).
    """
    check_out_dir(out_dir)
    existed = out_dir.exists()
    make_dir(out_dir)
    try:
        return _write(out_dir, parts, size=size, channels=channels, layout=layout, with_depth=with_depth, meta=meta,
                      progress=progress)
    except BaseException:
        shutil.rmtree(out_dir, ignore_errors=True)
        if existed:
            out_dir.mkdir(exist_ok=True)
        raise


def _write(out_dir: Path, parts: dict[str, list[Part]], *, size: int, channels: int, layout: str, with_depth: bool,
           meta: dict, progress: bool) -> dict:
    from tqdm import tqdm

    total = sum(len(p) for split_parts in parts.values() for p in split_parts)
    bar = tqdm(total=total, unit="frame", desc="dataset", disable=not progress, mininterval=1.0)
    counts = {}
    for split in SPLITS:
        split_parts = parts.get(split, [])
        n = sum(len(p) for p in split_parts)
        folder = out_dir / split
        folder.mkdir()
        arrays = {
            "images": np.lib.format.open_memmap(folder / "images.npy", mode="w+", dtype=np.uint8, shape=(n, size, size, channels)),
        }
        for name, dtype in ARRAY_DTYPES.items():
            arrays[name] = np.lib.format.open_memmap(folder / f"{name}.npy", mode="w+", dtype=dtype, shape=(n,))
        if with_depth:
            arrays["depth"] = np.lib.format.open_memmap(folder / "depth.npy", mode="w+", dtype=np.float16, shape=(n, size, size))
        if meta.get("hazard_types") is not None:
            arrays["hazard"] = np.lib.format.open_memmap(folder / "hazard.npy", mode="w+", dtype=np.int8, shape=(n,))
        row = 0
        for part in split_parts:
            m = len(part)
            sl = slice(row, row + m)
            arrays["auto_positive"][sl] = part.auto_positive
            arrays["hand_label"][sl] = part.hand_label
            arrays["truth"][sl] = part.truth
            arrays["walk"][sl] = part.walk_index
            arrays["frame"][sl] = part.frame
            arrays["t_s"][sl] = part.t_s
            if "hazard" in arrays:
                arrays["hazard"][sl] = -1 if part.hazard is None else part.hazard
            written = 0
            for i, image in enumerate(part.images()):
                arrays["images"][row + i] = image
                written += 1
                bar.update(1)
            if written != m:
                raise UserError(f"{meta['walks'][part.walk_index]['path']}: gave {written} images where {m} were expected")
            if with_depth and part.depth is not None:
                for i, depth in enumerate(part.depth()):
                    arrays["depth"][row + i] = depth
            row += m
        counts[split] = _counts(np.asarray(arrays["auto_positive"]), np.asarray(arrays["hand_label"]), np.asarray(arrays["truth"]))
        for array in arrays.values():
            array.flush()
        del arrays
    bar.close()
    description = {
        "format": DATASET_FORMAT,
        "image_size": size,
        "channels": channels,
        "layout": layout,
        "depth": with_depth,
        "fingerprint": fingerprint(out_dir),
        "splits": counts,
        **meta,
    }
    atomic_write_text(out_dir / "dataset.json", json.dumps(description, indent=2) + "\n")
    return description
