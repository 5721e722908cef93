"""Released image sets -> a dataset folder: the GONet release, and ``<env>/{free,blocked}`` folders.

Images are read and area-resized to the dataset's size; times are unknown (t_s = NaN), so
there is no speed rule: the folders say which images are positives and which hand labelled.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from walkaid.data.dataset import SPLITS
from walkaid.data.dataset_writer import Part, check_out_dir, check_size, write_dataset
from walkaid.data.image_files import image_files, name_order, read_image
from walkaid.data.splits import assign_splits
from walkaid.errors import UserError, require_folder

log = logging.getLogger(__name__)


def _images_in(folder: Path) -> list[Path]:
    return image_files(folder) if folder.is_dir() else []


CLASSES = ("free", "blocked")  # an environment's folders of traversable and of blocked images


def environment_classes(src: Path) -> dict[Path, dict[str, bool]]:
    """Per folder of ``src`` (hidden ones aside, in name order): whether its free/ and its blocked/ hold images."""
    folders = sorted(p for p in src.iterdir() if p.is_dir() and not p.name.startswith("."))
    return {env: {cls: bool(_images_in(env / cls)) for cls in CLASSES} for env in folders}


def _read_rgb(path: Path, size: int) -> np.ndarray:
    """uint8 (size, size, 3) RGB from an image file: its central square (as the live loop takes a frame's
    lens, half the shorter side about the centre, never stretched), area-resized if needed."""
    import cv2

    image = read_image(path)
    h, w = image.shape[:2]
    side = min(h, w)
    image = image[(h - side) // 2 : (h - side) // 2 + side, (w - side) // 2 : (w - side) // 2 + side]
    if image.shape[:2] != (size, size):
        interpolation = cv2.INTER_AREA if min(image.shape[:2]) >= size else cv2.INTER_LINEAR
        image = cv2.resize(image, (size, size), interpolation=interpolation)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _file_images(files: list[list[Path]], size: int) -> Callable[[], Iterator[np.ndarray]]:
    """Yield one image per row; a row of two files (left, right) gives 6 channels."""
    return lambda: (np.concatenate([_read_rgb(f, size) for f in row], axis=2) for row in files)


def _files_part(walk_index: int, files: list[list[Path]], size: int, auto: bool, hand: int) -> Part:
    n = len(files)
    return Part(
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
    check_out_dir(Path(out_dir))
    check_size(size)
    require_folder(src, "the GONet release with hand_labelled_dataset/ and whole_dataset/")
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
    parts: dict[str, list[Part]] = {s: [] for s in SPLITS}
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
    return write_dataset(Path(out_dir), parts, size=size, channels=channels, layout="stereo" if stereo else "mono",
                          with_depth=False, meta=meta, progress=progress)


def import_folders(
    src: str | Path, out_dir: str | Path, size: int = 128, seed: int = 0, val_fraction: float = 0.15,
    test_fraction: float = 0.15, free_as_positive: bool = True, progress: bool = True, split: str | None = None,
) -> dict:
    """Import ``SRC/<env>/{free,blocked}/*.jpg`` (e.g. JetBot collision-avoidance sets).

    Each environment plays the role of a building (split by environment). ``free`` → hand
    label 1, ``blocked`` → 0. With ``free_as_positive`` the free images are also the
    ``auto_positive`` set the GAN trains on (there is no speed telemetry to apply the rule to);
    that is only done in the train split, so val / test stay a clean hand-labelled benchmark.
    ``split`` puts every environment in that one split instead of dealing them (any number of
    environments; for a tree that is only ever tested on).
    """
    src = Path(src)
    check_out_dir(Path(out_dir))
    check_size(size)
    if seed < 0:
        raise UserError(f"--seed must be 0 or more, got {seed}")
    require_folder(src, "<env>/free/*.jpg and <env>/blocked/*.jpg")
    classes = environment_classes(src)
    envs = [p.name for p, has in classes.items() if any(has.values())]
    for dropped in (p for p, has in classes.items() if not any(has.values())):  # Free/, an empty folder: said, not left out in silence
        log.warning("%s: neither free/ nor blocked/ images (named in lower case): not imported", dropped)
    if not envs:
        raise UserError(f"{src}: no <env>/free or <env>/blocked image folders found")
    split_of = {env: split for env in envs} if split else assign_splits(
        envs, val_fraction, test_fraction, seed, unit="environment(s)",
        remedy="SRC needs 3 or more <env> folders, each with free/ or blocked/ images")
    parts: dict[str, list[Part]] = {s: [] for s in SPLITS}
    walks = []
    for env in envs:
        split = split_of[env]
        files = sorted([(p, 1) for p in _images_in(src / env / "free")] + [(p, 0) for p in _images_in(src / env / "blocked")],
                       key=lambda item: name_order(item[0]))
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
    return write_dataset(Path(out_dir), parts, size=size, channels=3, layout="mono", with_depth=False, meta=meta, progress=progress)
