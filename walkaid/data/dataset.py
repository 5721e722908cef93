"""Training datasets: the folder format, and reading it.

The format is docs/architecture.md "Dataset": ``DIR/dataset.json`` plus, per split (train,
val, test), one .npy per array, all in walk-then-frame order so GONet+T sequences can be cut.
Labels: ``auto_positive`` (the speed rule), ``hand_label`` (1 / 0 / -1), ``truth`` (simulator
ground truth where known). ``dataset.json`` is written last: a folder without it is an
unfinished build.

The other concepts of a dataset live beside this module:

    walkaid/data/splits.py          which building (or walk, or stretch of time) goes to which split
    walkaid/data/flip.py            the left-right flip, the one augmentation that keeps traversability
    walkaid/data/dataset_writer.py  streaming the arrays to disk, then dataset.json
    walkaid/data/build.py           recorded walks -> a dataset (labels, hand-labelled sample, preprocessing)
    walkaid/data/importers.py       released image sets (GONet, <env>/free|blocked folders) -> a dataset
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from walkaid.errors import UserError

DATASET_FORMAT = "walkaid-dataset/1"
SPLITS = ("train", "val", "test")
ARRAYS = ("images", "auto_positive", "hand_label", "truth", "walk", "frame", "t_s")
ARRAY_DTYPES = {
    "auto_positive": np.bool_, "hand_label": np.int8, "truth": np.int8,
    "walk": np.int32, "frame": np.int32, "t_s": np.float32,
}


def fingerprint(out_dir: str | Path, splits: Iterable[str] = SPLITS) -> str:
    """sha256 over every split's arrays (names, shapes, dtypes and bytes), in a fixed order.

    ``hazard.npy`` is left out: it only names what blocks a frame, read from the same truth.csv
    as ``truth``, so a dataset rebuilt with it keeps the fingerprint its runs were trained on.
    """
    out_dir = Path(out_dir)
    digest = hashlib.sha256()
    for split in splits:
        for name in ARRAYS + ("depth",):
            path = out_dir / split / f"{name}.npy"
            if not path.exists():
                continue
            array = np.load(path, mmap_mode="r")
            digest.update(f"{split}/{name}:{array.dtype.str}:{array.shape}".encode())
            flat = array.reshape(len(array), int(np.prod(array.shape[1:]))) if array.ndim > 1 else array  # (an empty split too)
            step = max(1, (64 << 20) // max(1, flat[:1].nbytes))  # ~64 MB at a time
            for start in range(0, len(flat), step):
                digest.update(np.ascontiguousarray(flat[start : start + step]).tobytes())
    return digest.hexdigest()



@dataclass
class Split:
    """One split's arrays, memory-mapped (see docs/architecture.md "Dataset")."""

    name: str
    images: np.ndarray  # uint8 (N, S, S, C) RGB
    auto_positive: np.ndarray  # bool (N,)
    hand_label: np.ndarray  # int8 (N,) 1 / 0 / -1
    truth: np.ndarray  # int8 (N,) 1 / 0 / -1
    walk: np.ndarray  # int32 (N,)
    frame: np.ndarray  # int32 (N,)
    t_s: np.ndarray  # float32 (N,), NaN where times are unknown (imports)
    depth: np.ndarray | None = None  # float16 (N, S, S)
    hazard: np.ndarray | None = None  # int8 (N,): what blocks the frame, an index into meta["hazard_types"]; -1 none

    def __len__(self) -> int:
        return len(self.images)

    @property
    def labelled(self) -> np.ndarray:
        """Indices of hand-labelled frames."""
        return np.flatnonzero(np.asarray(self.hand_label) >= 0)

    @property
    def unlabelled(self) -> np.ndarray:
        """Indices neither auto-positive nor hand labelled: what re-annotation labels."""
        return np.flatnonzero(~np.asarray(self.auto_positive) & (np.asarray(self.hand_label) < 0))

    def sequences(self, length: int) -> np.ndarray:
        """int (M, length): start..start+length-1 index runs of consecutive frames of one walk."""
        walk, frame = np.asarray(self.walk), np.asarray(self.frame)
        if len(walk) < length:
            return np.zeros((0, length), np.int64)
        starts = np.arange(len(walk) - length + 1)
        same_walk = walk[starts] == walk[starts + length - 1]
        consecutive = frame[starts + length - 1] - frame[starts] == length - 1
        good = starts[same_walk & consecutive]
        return good[:, None] + np.arange(length)[None, :]


@dataclass
class Dataset:
    """A dataset folder: ``meta`` is dataset.json, ``splits`` the arrays per split."""

    path: Path
    meta: dict
    image_size: int
    channels: int
    layout: str
    fingerprint: str
    splits: dict[str, Split] = field(default_factory=dict)


def load_dataset(path: str | Path) -> Dataset:
    """Open a dataset folder (arrays memory-mapped); a problem is a one-line UserError naming the file."""
    path = Path(path)
    meta_path = path / "dataset.json"
    if not path.is_dir():
        what = "a file, not a dataset folder" if path.exists() else "no such dataset folder"
        raise UserError(f"{path}: {what} (`walkaid dataset build` makes one)")
    if not meta_path.is_file():
        raise UserError(f"{meta_path}: missing (not a walkaid dataset, or its build did not finish)")
    try:
        meta = json.loads(meta_path.read_text())
        image_size, channels = int(meta["image_size"]), int(meta["channels"])
        fp = str(meta["fingerprint"])
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise UserError(f"{meta_path}: unreadable dataset description ({exc})") from None
    if meta.get("format") != DATASET_FORMAT:
        raise UserError(f"{meta_path}: format {meta.get('format')!r}, expected {DATASET_FORMAT!r}")
    ds = Dataset(path, meta, image_size, channels, meta.get("layout", "mono"), fp)
    n_walks = len(meta.get("walks", []))
    for split in SPLITS:
        arrays = {}
        names = ARRAYS + (("depth",) if meta.get("depth") else ()) + (("hazard",) if meta.get("hazard_types") is not None else ())
        for name in names:
            file = path / split / f"{name}.npy"
            if not file.is_file():
                raise UserError(f"{file}: missing (every split needs {', '.join(a + '.npy' for a in names)})")
            try:
                arrays[name] = np.load(file, mmap_mode="r")
            except (ValueError, OSError, EOFError) as exc:  # EOFError: an empty file
                from walkaid.data.walk import npy_problem

                raise UserError(f"{file}: {npy_problem(file, exc)}") from None
        n = len(arrays["images"])
        for name, array in arrays.items():
            expected = np.uint8 if name == "images" else np.float16 if name == "depth" else np.int8 if name == "hazard" else ARRAY_DTYPES[name]
            if len(array) != n:
                raise UserError(f"{path / split / (name + '.npy')}: {len(array)} rows, images.npy has {n}")
            if array.dtype != expected:
                raise UserError(f"{path / split / (name + '.npy')}: dtype {array.dtype}, expected {np.dtype(expected)}")
        if arrays["images"].shape[1:] != (image_size, image_size, channels):
            raise UserError(f"{path / split / 'images.npy'}: shape {arrays['images'].shape}, dataset.json says (N, {image_size}, {image_size}, {channels})")
        if n and (int(np.max(arrays["walk"])) >= n_walks or int(np.min(arrays["walk"])) < 0):
            raise UserError(f"{path / split / 'walk.npy'}: walk index outside dataset.json's {n_walks} walks")
        ds.splits[split] = Split(split, **arrays)
    return ds


def _blocked_note(counts: dict) -> str:
    """" (x% blocked by the truth)" for the auto positives, where the split has truth."""
    known = counts.get("auto_positive_truth_blocked")
    if known is None or not counts.get("auto_positive") or not counts.get("truth_negative", 0) + counts.get("truth_positive", 0):
        return ""
    return f" ({100 * known / counts['auto_positive']:.1f}% blocked by the truth)"


def describe(ds: Dataset) -> str:
    """A few lines for `walkaid dataset info`."""
    lines = [f"{ds.path}: {ds.meta['format']}, {ds.image_size}x{ds.image_size}x{ds.channels} ({ds.layout})"
             + (", with depth" if ds.meta.get("depth") else ""), f"fingerprint {ds.fingerprint}"]
    for split in SPLITS:
        c = ds.meta["splits"].get(split, {})
        buildings = ds.meta.get("buildings", {}).get(split, [])
        lines.append(
            f"{split:5s} {c.get('frames', 0):7d} frames: {c.get('auto_positive', 0)} auto-positive"
            f"{_blocked_note(c)}, "
            f"{c.get('hand_positive', 0)}/{c.get('hand_negative', 0)} hand +/-, {c.get('unlabelled', 0)} unlabelled; "
            f"buildings: {', '.join(buildings) or '-'}"
        )
    short = ds.meta.get("annotation", {}).get("hand_shortfall", {})
    for split, s in short.items():
        if s.get("positive") or s.get("negative"):
            lines.append(f"note: {split} has {s['positive']} fewer hand positives and {s['negative']} fewer hand negatives than asked (not enough frames)")
    return "\n".join(lines)
