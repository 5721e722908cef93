"""Training datasets: recorded walks (or released image sets) → preprocessed .npy arrays.

The output is docs/architecture.md "Dataset": ``DIR/dataset.json`` plus, per split (train,
val, test), one .npy per array, all in walk-then-frame order so GONet+T sequences can be cut.
Splits are by building (no building in two splits: frames of one building look alike and
would leak). Labels:

* ``auto_positive``: the speed rule (:func:`walkaid.data.annotate.auto_positive`);
* ``hand_label``: hand labels from labels.csv, topped up for simulated walks by sampling
  ``hand_per_class`` frames per class and split from truth.csv (the paper's small
  hand-labelled set);
* ``truth``: simulator ground truth where known.

Building streams each video once into preallocated ``np.lib.format.open_memmap`` arrays, so
memory stays flat however long the walks are. ``dataset.json`` is written last: a folder
without it is an unfinished build.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator, Literal

import numpy as np

from walkaid.data.annotate import MIN_SPEED_MPS, WINDOW_S
from walkaid.errors import UserError
from walkaid.outdir import require_empty_dir
from walkaid.horizon import HORIZON_M, truth_traversable

DATASET_FORMAT = "walkaid-dataset/1"
SPLITS = ("train", "val", "test")
ARRAYS = ("images", "auto_positive", "hand_label", "truth", "walk", "frame", "t_s")
_DTYPES = {
    "auto_positive": np.bool_, "hand_label": np.int8, "truth": np.int8,
    "walk": np.int32, "frame": np.int32, "t_s": np.float32,
}
_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


# --------------------------------------------------------------------------- pure helpers


def assign_splits(units: Iterable[str], val_fraction: float, test_fraction: float, seed: int) -> dict[str, str]:
    """Deal units (buildings or walks) to train / val / test: at least one each, seeded.

    Raises UserError when there are fewer than three units.
    """
    names = sorted(set(units))
    if len(names) < 3:
        raise UserError(
            f"only {len(names)} building(s) or walk(s) ({', '.join(names) or 'none'}): train, val and test need 3; "
            "record more, or pass --split-by walk (3 walks or more) or --split-by time (each walk cut by time)"
        )
    if not (0 < val_fraction < 1 and 0 < test_fraction < 1 and val_fraction + test_fraction < 1):
        raise UserError(f"--val-fraction {val_fraction} and --test-fraction {test_fraction} must be in (0, 1) and sum below 1")
    order = [names[i] for i in np.random.default_rng(seed).permutation(len(names))]
    n_test = max(1, round(len(names) * test_fraction))
    n_val = max(1, round(len(names) * val_fraction))
    while len(names) - n_test - n_val < 1:
        if n_test >= n_val and n_test > 1:
            n_test -= 1
        else:
            n_val -= 1
    out = {name: "test" for name in order[:n_test]}
    out.update({name: "val" for name in order[n_test : n_test + n_val]})
    out.update({name: "train" for name in order[n_test + n_val :]})
    return out


def sample_hand_labels(
    truth: np.ndarray, existing: np.ndarray, per_class: int, rng: np.random.Generator
) -> tuple[np.ndarray, dict[int, int]]:
    """int8 (N,) hand labels: ``existing`` (1 / 0 / -1) topped up from ``truth`` to ``per_class`` per class.

    Returns the labels and, per class, how many were wanted but not available.
    """
    hand = np.asarray(existing, np.int8).copy()
    shortfall: dict[int, int] = {}
    for cls in (1, 0):
        need = per_class - int((hand == cls).sum())
        candidates = np.flatnonzero((truth == cls) & (hand < 0))
        take = min(max(need, 0), len(candidates))
        if take:
            hand[rng.choice(candidates, size=take, replace=False)] = cls
        shortfall[cls] = max(need, 0) - take
    return hand, shortfall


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


def flip_depth(depth):
    """Mirror depth maps (N, S, S) or (S, S) left-right, to go with :func:`flip_horizontal`."""
    if hasattr(depth, "detach"):
        import torch

        return torch.flip(depth, dims=(depth.ndim - 1,))
    return np.ascontiguousarray(np.flip(depth, axis=-1))


def random_flip(images, rng: np.random.Generator, stereo: bool = False, p: float = 0.5, depth=None):
    """Flip each image of a batch (N, S, S, C) with probability ``p``; returns (images, depth)."""
    flip = rng.random(len(images)) < p
    out = np.array(images, copy=True)
    if flip.any():
        out[flip] = flip_horizontal(out[flip], stereo=stereo)
    if depth is None:
        return out, None
    depth_out = np.array(depth, copy=True)
    if flip.any():
        depth_out[flip] = flip_depth(depth_out[flip])
    return out, depth_out


# --------------------------------------------------------------------------- writing


@dataclass
class _Part:
    """A run of consecutive rows from one walk (or one image folder) for one split."""

    walk_index: int
    auto_positive: np.ndarray  # bool (n,)
    hand_label: np.ndarray  # int8 (n,)
    truth: np.ndarray  # int8 (n,)
    frame: np.ndarray  # int32 (n,)
    t_s: np.ndarray  # float32 (n,)
    images: Callable[[], Iterator[np.ndarray]]  # yields uint8 (S, S, C) RGB, n of them
    depth: Callable[[], Iterator[np.ndarray]] | None = None  # yields float (S, S)

    def __len__(self) -> int:
        return len(self.frame)


def _check_out_dir(out_dir: Path) -> None:
    require_empty_dir(out_dir, "pick a new --out; nothing is overwritten")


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


def fingerprint(out_dir: str | Path, splits: Iterable[str] = SPLITS) -> str:
    """sha256 over every split's arrays (names, shapes, dtypes and bytes), in a fixed order."""
    out_dir = Path(out_dir)
    digest = hashlib.sha256()
    for split in splits:
        for name in ARRAYS + ("depth",):
            path = out_dir / split / f"{name}.npy"
            if not path.exists():
                continue
            array = np.load(path, mmap_mode="r")
            digest.update(f"{split}/{name}:{array.dtype.str}:{array.shape}".encode())
            flat = array.reshape(len(array), -1) if array.ndim > 1 else array
            step = max(1, (64 << 20) // max(1, flat[:1].nbytes))  # ~64 MB at a time
            for start in range(0, len(flat), step):
                digest.update(np.ascontiguousarray(flat[start : start + step]).tobytes())
    return digest.hexdigest()


def _write_dataset(
    out_dir: Path,
    parts: dict[str, list[_Part]],
    *,
    size: int,
    channels: int,
    layout: str,
    with_depth: bool,
    meta: dict,
    progress: bool,
) -> dict:
    """Stream every part into preallocated memmaps, then fingerprint and write dataset.json."""
    from tqdm import tqdm

    _check_out_dir(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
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
        for name, dtype in _DTYPES.items():
            arrays[name] = np.lib.format.open_memmap(folder / f"{name}.npy", mode="w+", dtype=dtype, shape=(n,))
        if with_depth:
            arrays["depth"] = np.lib.format.open_memmap(folder / "depth.npy", mode="w+", dtype=np.float16, shape=(n, size, size))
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
    tmp = out_dir / "dataset.json.tmp"
    tmp.write_text(json.dumps(description, indent=2) + "\n")
    os.replace(tmp, out_dir / "dataset.json")
    return description


# --------------------------------------------------------------------------- from recorded walks


@dataclass
class BuildOptions:
    """Settings of ``walkaid dataset build`` (see its --help)."""

    size: int = 128
    hand_per_class: int = 400
    seed: int = 0
    val_fraction: float = 0.15
    test_fraction: float = 0.15
    split_by: Literal["building", "walk", "time"] = "building"
    window_s: float = WINDOW_S
    min_speed_mps: float = MIN_SPEED_MPS
    horizon_m: float = HORIZON_M
    view_fov_deg: float = 180.0  # the part of the fisheye kept (walkaid.data.fisheye.View)
    view_pitch_deg: float = 0.0
    depth: bool = False
    progress: bool = True


def _walk_images(walk, pre, start: int, stop: int) -> Callable[[], Iterator[np.ndarray]]:
    return lambda: (pre.to_uint8(frame.image_bgr) for frame in walk.frames(start, stop))


def _walk_depth(walk, pre, start: int, stop: int) -> Callable[[], Iterator[np.ndarray]]:
    def run():
        depth = walk.depth()
        for i in range(start, stop):
            yield pre.to_depth(np.asarray(depth[i], np.float32))

    return run


def time_split_ranges(n: int, val_fraction: float, test_fraction: float) -> dict[str, tuple[int, int]]:
    """``--split-by time``: one walk cut into train, then val, then test frames (each non-empty)."""
    if n < 3:
        raise UserError(f"a walk of {n} frame(s) cannot be cut into train, val and test")
    n_test = max(1, round(n * test_fraction))
    n_val = max(1, round(n * val_fraction))
    n_train = max(1, n - n_val - n_test)
    n_val = n - n_train - n_test if n_train + n_val + n_test > n else n_val
    return {"train": (0, n_train), "val": (n_train, n_train + n_val), "test": (n_train + n_val, n)}


def build_dataset(walk_dirs: list[str | Path], out_dir: str | Path, options: BuildOptions | None = None, fisheye=None) -> dict:
    """Build a dataset folder from recorded walks; returns dataset.json's content.

    Everything is validated (walks, layouts, buildings, positives) before anything is written.
    ``fisheye`` is an optional :class:`walkaid.config.FisheyeConfig` for rotation and masking;
    each walk's camera intrinsics set the circle.
    """
    from walkaid.data.annotate import speed_rule
    from walkaid.data.fisheye import Preprocessor, View, fisheye_for_camera
    from walkaid.data.walk import open_walk

    opt = options or BuildOptions()
    view = View(opt.view_fov_deg, opt.view_pitch_deg)
    out_dir = Path(out_dir)
    _check_out_dir(out_dir)
    if not walk_dirs:
        raise UserError("no walks given (--walks W1 W2 ...)")
    if opt.size < 8:
        raise UserError(f"--size must be >= 8, got {opt.size}")
    if opt.hand_per_class < 0:
        raise UserError(f"--hand-per-class must be >= 0, got {opt.hand_per_class}")
    resolved = [Path(p).resolve() for p in walk_dirs]
    if len(set(resolved)) != len(resolved):
        raise UserError("a walk is listed twice in --walks")
    walks = [open_walk(p) for p in walk_dirs]
    layouts = {w.meta.layout for w in walks}
    if len(layouts) > 1:
        raise UserError(f"walks mix layouts {sorted(layouts)}: a dataset is all mono or all stereo-sbs")
    layout = layouts.pop()
    if opt.depth:
        if layout != "mono":
            raise UserError("--depth needs mono walks (the RGB-D baseline)")
        missing = [str(w.path) for w in walks if not w.has_depth]
        if missing:
            raise UserError(f"{missing[0]}: no depth.npy, but --depth was given")
    if opt.split_by == "building":
        unnamed = [str(w.path) for w in walks if not w.meta.building]
        if unnamed:
            raise UserError(f"{unnamed[0]}/walk.yaml: no building (set it, or pass --split-by walk)")
        unit_of = [w.meta.building for w in walks]
    elif opt.split_by in ("walk", "time"):
        unit_of = [str(p) for p in resolved]
    else:
        raise UserError(f"--split-by must be building, walk or time, got {opt.split_by!r}")
    if opt.split_by == "time":
        if not (0 < opt.val_fraction < 1 and 0 < opt.test_fraction < 1 and opt.val_fraction + opt.test_fraction < 1):
            raise UserError(f"--val-fraction {opt.val_fraction} and --test-fraction {opt.test_fraction} must be in (0, 1) and sum below 1")
        ranges = [time_split_ranges(len(w), opt.val_fraction, opt.test_fraction) for w in walks]
    else:
        split_of_unit = assign_splits(unit_of, opt.val_fraction, opt.test_fraction, opt.seed)
        ranges = [{split_of_unit[unit_of[i]]: (0, len(w))} for i, w in enumerate(walks)]

    # Labels per walk, then hand labels sampled per split.
    per_walk = []
    for index, walk in enumerate(walks):
        n = len(walk)
        auto = speed_rule(walk.telemetry, opt.window_s, opt.min_speed_mps, opt.horizon_m)
        truth = truth_traversable(walk.truth, opt.horizon_m) if walk.truth is not None else np.full(n, -1, np.int8)
        hand = np.full(n, -1, np.int8)
        rows = walk.labels[walk.labels["source"] == "hand"]
        hand[rows["frame"]] = rows["label"]
        for split, (start, stop) in ranges[index].items():
            per_walk.append((index, walk, split, auto[start:stop], truth[start:stop], hand[start:stop], start, stop))
    rng = np.random.default_rng(opt.seed)
    parts: dict[str, list[_Part]] = {s: [] for s in SPLITS}
    shortfall: dict[str, dict[str, int]] = {}
    for split in SPLITS:
        members = [p for p in per_walk if p[2] == split]
        if not members:
            continue
        truth = np.concatenate([p[4] for p in members])
        hand, short = sample_hand_labels(truth, np.concatenate([p[5] for p in members]), opt.hand_per_class, rng)
        shortfall[split] = {"positive": short[1], "negative": short[0]}
        offset = 0
        for index, walk, _, auto, walk_truth, _, start, stop in members:
            n = stop - start
            pre = Preprocessor(fisheye_for_camera(walk.meta.camera, walk.meta.layout, fisheye), (walk.meta.height_px, walk.meta.width_px), opt.size, layout, view)
            parts[split].append(_Part(
                walk_index=index, auto_positive=auto, hand_label=hand[offset : offset + n], truth=walk_truth,
                frame=np.arange(start, stop, dtype=np.int32), t_s=walk.telemetry["t_s"][start:stop].astype(np.float32),
                images=_walk_images(walk, pre, start, stop),
                depth=_walk_depth(walk, pre, start, stop) if opt.depth else None,
            ))
            offset += n
    train_positives = sum(int(p.auto_positive.sum()) for p in parts["train"])
    if train_positives == 0:
        raise UserError(
            f"no positives in the train split: no walk there moved {opt.window_s} s at >= {opt.min_speed_mps} m/s "
            f"and then {opt.horizon_m:g} m straight ahead (check telemetry.csv speeds, or --window-s / --min-speed-mps / --horizon)"
        )
    meta = {
        "view": None if view.whole else {"fov_deg": view.fov_deg, "pitch_deg": view.pitch_deg},
        "buildings": {s: sorted({walks[p[0]].meta.building for p in per_walk if p[2] == s}) for s in SPLITS},
        "walks": [
            {"path": str(resolved[i]), "building": w.meta.building, "frames": len(w), "split": "+".join(ranges[i]),
             "frame_ranges": {split: list(r) for split, r in ranges[i].items()},
             "source": w.meta.source, "fps": w.meta.fps, "timed": True}
            for i, w in enumerate(walks)
        ],
        "annotation": {
            "rule": "moved continuously for window_s at >= min_speed_mps, then on straight ahead for horizon_m: "
                    "the middle frame is auto_positive; truth is 'nothing in the corridor within horizon_m'",
            "window_s": opt.window_s, "min_speed_mps": opt.min_speed_mps, "horizon_m": opt.horizon_m,
            "hand_per_class": opt.hand_per_class, "hand_from": "labels.csv source=hand, then sampled from truth.csv",
            "hand_shortfall": shortfall, "seed": opt.seed, "split_by": opt.split_by,
            "val_fraction": opt.val_fraction, "test_fraction": opt.test_fraction,
        },
    }
    channels = 6 if layout == "stereo-sbs" else 3
    return _write_dataset(
        out_dir, parts, size=opt.size, channels=channels, layout="stereo" if channels == 6 else "mono",
        with_depth=opt.depth, meta=meta, progress=opt.progress,
    )


# --------------------------------------------------------------------------- importers


def _natural_key(path: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _images_in(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted((p for p in folder.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES), key=_natural_key)


def _read_rgb(path: Path, size: int) -> np.ndarray:
    """uint8 (size, size, 3) RGB from an image file (area-resized if needed)."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"{path}: not a readable image")
    if image.shape[:2] != (size, size):
        interpolation = cv2.INTER_AREA if min(image.shape[:2]) >= size else cv2.INTER_LINEAR
        image = cv2.resize(image, (size, size), interpolation=interpolation)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _file_images(files: list[list[Path]], size: int) -> Callable[[], Iterator[np.ndarray]]:
    """Yield one image per row; a row of two files (left, right) gives 6 channels."""
    return lambda: (np.concatenate([_read_rgb(f, size) for f in row], axis=2) for row in files)


def _files_part(walk_index: int, files: list[list[Path]], size: int, auto: bool, hand: int) -> _Part:
    n = len(files)
    return _Part(
        walk_index=walk_index, auto_positive=np.full(n, auto), hand_label=np.full(n, hand, np.int8),
        truth=np.full(n, -1, np.int8), frame=np.arange(n, dtype=np.int32), t_s=np.full(n, np.nan, np.float32),
        images=_file_images(files, size),
    )


GONET_SPLITS = {"train": "train", "vali": "val", "test": "test"}


def import_gonet(src: str | Path, out_dir: str | Path, size: int = 128, mono: bool = False, progress: bool = True) -> dict:
    """Import the released GONet dataset (already-cropped 128x128 images).

    ``hand_labelled_dataset/data_{train,vali,test}_annotation/{positive,negative}_{L,R}/`` →
    hand labels; ``whole_dataset/data_{train,vali,test}/{positive,unlabel}_{L,R}/`` → auto
    positives and unlabelled frames. ``_L`` / ``_R`` pairs (same file names) become 6-channel
    stereo images unless ``mono`` (left camera only) or no ``_R`` folders exist. File order is
    kept (natural sort); times are unknown (t_s = NaN).
    """
    src = Path(src)
    _check_out_dir(Path(out_dir))
    if not src.is_dir():
        raise UserError(f"{src}: no such folder (expected the GONet release with hand_labelled_dataset/ and whole_dataset/)")
    groups = []  # (split, name, folder_base, auto, hand)
    for release, split in GONET_SPLITS.items():
        for cls, hand in (("positive", 1), ("negative", 0)):
            groups.append((split, f"hand/{release}/{cls}", src / "hand_labelled_dataset" / f"data_{release}_annotation" / cls, False, hand))
        for cls, auto in (("positive", True), ("unlabel", False)):
            groups.append((split, f"whole/{release}/{cls}", src / "whole_dataset" / f"data_{release}" / cls, auto, -1))
    found = [g for g in groups if _images_in(Path(f"{g[2]}_L"))]
    if not found:
        raise UserError(f"{src}: no GONet image folders found (e.g. whole_dataset/data_train/positive_L/*.jpg)")
    stereo = not mono and any(Path(f"{g[2]}_R").is_dir() for g in found)
    parts: dict[str, list[_Part]] = {s: [] for s in SPLITS}
    walks = []
    for split, name, base, auto, hand in found:
        left = _images_in(Path(f"{base}_L"))
        rows = [[p] for p in left]
        if stereo:
            right_dir = Path(f"{base}_R")
            right = {p.name: p for p in _images_in(right_dir)}
            missing = [p.name for p in left if p.name not in right]
            if missing:
                raise UserError(f"{right_dir}: no {missing[0]} to pair with {base}_L/{missing[0]} (or pass --mono)")
            rows = [[p, right[p.name]] for p in left]
        parts[split].append(_files_part(len(walks), rows, size, auto, hand))
        walks.append({"path": str(base) + "_L", "name": name, "building": f"gonet-{split}", "frames": len(rows),
                      "split": split, "source": "GONet release", "timed": False})
    if not any(p.auto_positive.any() for p in parts["train"]):
        raise UserError(f"{src}: no positives in whole_dataset/data_train/positive_L (the GAN trains on them)")
    meta = {
        "buildings": {s: [f"gonet-{s}"] if parts[s] else [] for s in SPLITS},
        "walks": walks,
        "annotation": {"rule": "from the GONet release folders: whole/positive = auto_positive, hand_labelled = hand_label",
                       "imported_from": str(src)},
    }
    channels = 6 if stereo else 3
    return _write_dataset(Path(out_dir), parts, size=size, channels=channels, layout="stereo" if stereo else "mono",
                          with_depth=False, meta=meta, progress=progress)


def import_folders(
    src: str | Path, out_dir: str | Path, size: int = 128, seed: int = 0, val_fraction: float = 0.15,
    test_fraction: float = 0.15, free_as_positive: bool = True, progress: bool = True,
) -> dict:
    """Import ``SRC/<env>/{free,blocked}/*.jpg`` (e.g. JetBot collision-avoidance sets).

    Each environment plays the role of a building (split by environment). ``free`` → hand
    label 1, ``blocked`` → 0. With ``free_as_positive`` the free images are also the
    ``auto_positive`` set the GAN trains on (there is no speed telemetry to apply the rule to);
    that is only done in the train split, so val / test stay a clean hand-labelled benchmark.
    """
    src = Path(src)
    _check_out_dir(Path(out_dir))
    if not src.is_dir():
        raise UserError(f"{src}: no such folder (expected <env>/free/*.jpg and <env>/blocked/*.jpg)")
    envs = sorted(p.name for p in src.iterdir() if p.is_dir() and (_images_in(p / "free") or _images_in(p / "blocked")))
    if not envs:
        raise UserError(f"{src}: no <env>/free or <env>/blocked image folders found")
    split_of = assign_splits(envs, val_fraction, test_fraction, seed)
    parts: dict[str, list[_Part]] = {s: [] for s in SPLITS}
    walks = []
    for env in envs:
        split = split_of[env]
        files = sorted([(p, 1) for p in _images_in(src / env / "free")] + [(p, 0) for p in _images_in(src / env / "blocked")],
                       key=lambda item: _natural_key(item[0]))
        part = _files_part(len(walks), [[p] for p, _ in files], size, False, -1)
        part.hand_label = np.array([label for _, label in files], np.int8)
        if free_as_positive and split == "train":
            part.auto_positive = part.hand_label == 1
        parts[split].append(part)
        walks.append({"path": str(src / env), "name": env, "building": env, "frames": len(files), "split": split,
                      "source": "image folders", "timed": False})
    if not any(p.auto_positive.any() for p in parts["train"]):
        raise UserError(f"{src}: no free images in the train environments (the GAN trains on them)")
    meta = {
        "buildings": {s: sorted(e for e in envs if split_of[e] == s) for s in SPLITS},
        "walks": walks,
        "annotation": {"rule": "free = hand 1, blocked = hand 0" + ("; train free images are also auto_positive" if free_as_positive else ""),
                       "imported_from": str(src), "seed": seed, "split_by": "environment",
                       "val_fraction": val_fraction, "test_fraction": test_fraction},
    }
    return _write_dataset(Path(out_dir), parts, size=size, channels=3, layout="mono", with_depth=False, meta=meta, progress=progress)


# --------------------------------------------------------------------------- reading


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
        raise UserError(f"{path}: no such dataset folder (`walkaid dataset build` makes one)")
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
        names = ARRAYS + (("depth",) if meta.get("depth") else ())
        for name in names:
            file = path / split / f"{name}.npy"
            if not file.is_file():
                raise UserError(f"{file}: missing (every split needs {', '.join(a + '.npy' for a in names)})")
            try:
                arrays[name] = np.load(file, mmap_mode="r")
            except (ValueError, OSError) as exc:
                raise UserError(f"{file}: not a readable .npy file ({exc})") from None
        n = len(arrays["images"])
        for name, array in arrays.items():
            expected = np.uint8 if name == "images" else np.float16 if name == "depth" else _DTYPES[name]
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
