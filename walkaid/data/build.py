"""``walkaid dataset build``: recorded walks -> a dataset folder.

Labels per walk: ``auto_positive`` from the speed rule (:func:`walkaid.data.annotate.speed_rule`),
``hand_label`` from labels.csv, topped up for simulated walks by sampling ``hand_per_class``
frames per class and split from truth.csv (the paper's small hand-labelled set), ``truth``
from the simulator. Each walk's frames go through the fisheye preprocessing with the walk's
own camera (:func:`walkaid.data.fisheye.fisheye_for_camera`). Everything is checked before
anything is written.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator, Literal

import numpy as np

from walkaid.data.annotate import MIN_SPEED_MPS, WINDOW_S
from walkaid.data.dataset import SPLITS
from walkaid.data.dataset_writer import Part, check_out_dir, check_size, write_dataset
from walkaid.data.splits import assign_splits, check_fractions, time_split_ranges
from walkaid.errors import UserError
from walkaid.horizon import HORIZON_M, truth_traversable

if TYPE_CHECKING:
    from walkaid.data.walk import Walk

log = logging.getLogger(__name__)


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


# hazard.npy is int8: -1 for none, then one index per kind.
MAX_HAZARD_TYPES = 127


def blocking_hazard(walk, truth: np.ndarray, hazard_types: list[str], start: int, stop: int) -> np.ndarray | None:
    """int8 (stop - start,): what blocks each frame (its index in ``hazard_types``), -1 where the
    truth says traversable or is unknown; None for a walk without truth."""
    if walk.truth is None:
        return None
    code = {name: i for i, name in enumerate(hazard_types)}
    kinds = walk.truth["hazard_type"][start:stop]
    out = np.array([code.get(str(k), -1) for k in kinds], np.int8)
    out[np.asarray(truth) != 0] = -1
    return out


@dataclass(frozen=True)
class _WalkSlice:
    """The frames ``start:stop`` of walk number ``index``, in one split, with their labels."""

    index: int
    walk: Walk
    split: str
    auto: np.ndarray  # the speed rule's positives
    truth: np.ndarray  # the simulator's truth (-1 none)
    hand: np.ndarray  # labels.csv's hand labels (-1 none)
    start: int
    stop: int


def _check_walks(walks: list, opt: BuildOptions) -> str:
    """The walks' one layout; UserError when they mix layouts, lack depth for --depth or a building to split by."""
    first_of_layout = {}  # layout -> the first walk of it
    for walk in walks:
        first_of_layout.setdefault(walk.meta.layout, walk.path)
    if len(first_of_layout) > 1:
        named = ", ".join(f"{path} is {layout}" for layout, path in first_of_layout.items())
        raise UserError(f"walks mix layouts ({named}): a dataset is all mono or all stereo-sbs")
    layout = next(iter(first_of_layout))
    if opt.depth:
        if layout != "mono":
            raise UserError("--depth needs mono walks (the RGB-D baseline)")
        missing = [str(w.path) for w in walks if not w.has_depth]
        if missing:
            raise UserError(f"{missing[0]}: no depth.npy, but --depth was given")
        for walk in walks:
            walk.depth()  # its file and shape checked now, not mid-build
    if opt.split_by == "building":
        unnamed = [str(w.path) for w in walks if not w.meta.building]
        if unnamed:
            raise UserError(f"{unnamed[0]}/walk.yaml: no building, and the split is by building (a walk recorded by "
                            "`walkaid run --record` names none: write `building: NAME` into its walk.yaml, leave it out "
                            "of --walks, or pass --split-by walk)")
    elif opt.split_by not in ("walk", "time"):
        raise UserError(f"--split-by must be building, walk or time, got {opt.split_by!r}")
    return layout


def _split_ranges(walks: list, resolved: list[Path], opt: BuildOptions) -> list[dict[str, tuple[int, int]]]:
    """Per walk, the frame range of each split it has frames in: by building, by walk or by time."""
    if opt.split_by == "time":
        check_fractions(opt.val_fraction, opt.test_fraction)
        return [time_split_ranges(len(w), opt.val_fraction, opt.test_fraction) for w in walks]
    unit_of = [w.meta.building for w in walks] if opt.split_by == "building" else [str(p) for p in resolved]
    split_of_unit = assign_splits(unit_of, opt.val_fraction, opt.test_fraction, opt.seed)
    return [{split_of_unit[unit_of[i]]: (0, len(w))} for i, w in enumerate(walks)]


def build_dataset(walk_dirs: list[str | Path], out_dir: str | Path, options: BuildOptions | None = None, fisheye=None) -> dict:
    """Build a dataset folder from recorded walks; returns dataset.json's content.

    Everything is validated (walks, layouts, buildings, positives) before anything is written.
    ``fisheye`` is an optional :class:`walkaid.config.FisheyeConfig` for rotation and masking;
    each walk's camera intrinsics set the circle.
    """
    from walkaid.data.annotate import check_speed_rule, speed_rule
    from walkaid.data.fisheye import Preprocessor, View, fisheye_for_camera
    from walkaid.data.walk import open_walk

    opt = options or BuildOptions()
    view = View.from_flags(opt.view_fov_deg, opt.view_pitch_deg)
    out_dir = Path(out_dir)
    check_out_dir(out_dir)
    if not walk_dirs:
        raise UserError("no walks given (--walks W1 W2 ...)")
    check_size(opt.size)
    if opt.seed < 0:
        raise UserError(f"--seed must be 0 or more, got {opt.seed}")
    check_speed_rule(opt.window_s, opt.min_speed_mps)
    if opt.hand_per_class < 0:
        raise UserError(f"--hand-per-class must be >= 0, got {opt.hand_per_class}")
    resolved = [Path(p).resolve() for p in walk_dirs]
    given_as: dict[Path, str | Path] = {}
    for given, path in zip(walk_dirs, resolved):
        if path in given_as:
            raise UserError(f"--walks: {given} is listed twice (as {given_as[path]}); each walk's frames go into a dataset once")
        given_as[path] = given
    walks = [open_walk(p) for p in walk_dirs]
    layout = _check_walks(walks, opt)
    ranges = _split_ranges(walks, resolved, opt)

    # Labels per walk, then hand labels sampled per split.
    hazard_types = sorted({str(k) for w in walks if w.truth is not None for k in w.truth["hazard_type"] if k})
    if len(hazard_types) > MAX_HAZARD_TYPES:
        raise UserError(f"the walks name {len(hazard_types)} kinds of hazard (truth.csv hazard_type, hazards.csv what); "
                        f"a dataset holds at most {MAX_HAZARD_TYPES}: name them with a few words used again")
    per_walk = []
    for index, walk in enumerate(walks):
        n = len(walk)
        auto = speed_rule(walk.telemetry, opt.window_s, opt.min_speed_mps, opt.horizon_m)
        truth = truth_traversable(walk.truth, opt.horizon_m) if walk.truth is not None else np.full(n, -1, np.int8)
        hand = np.full(n, -1, np.int8)
        rows = walk.labels[walk.labels["source"] == "hand"]
        hand[rows["frame"]] = rows["label"]
        for split, (start, stop) in ranges[index].items():
            per_walk.append(_WalkSlice(index, walk, split, auto[start:stop], truth[start:stop], hand[start:stop], start, stop))
    rng = np.random.default_rng(opt.seed)
    parts: dict[str, list[Part]] = {s: [] for s in SPLITS}
    shortfall: dict[str, dict[str, int]] = {}
    for split in SPLITS:
        members = [p for p in per_walk if p.split == split]
        if not members:
            continue
        truth = np.concatenate([p.truth for p in members])
        hand, short = sample_hand_labels(truth, np.concatenate([p.hand for p in members]), opt.hand_per_class, rng)
        shortfall[split] = {"positive": short[1], "negative": short[0]}
        offset = 0
        for m in members:
            walk, start, stop, n = m.walk, m.start, m.stop, m.stop - m.start
            pre = Preprocessor(fisheye_for_camera(walk.meta.camera, walk.meta.layout, fisheye), (walk.meta.height_px, walk.meta.width_px), opt.size, layout, view)
            parts[split].append(Part(
                walk_index=m.index, auto_positive=m.auto, hand_label=hand[offset : offset + n], truth=m.truth,
                frame=np.arange(start, stop, dtype=np.int32), t_s=walk.telemetry["t_s"][start:stop].astype(np.float32),
                images=_walk_images(walk, pre, start, stop),
                depth=_walk_depth(walk, pre, start, stop) if opt.depth else None,
                hazard=blocking_hazard(walk, m.truth, hazard_types, start, stop),
            ))
            offset += n
    train_positives = sum(int(p.auto_positive.sum()) for p in parts["train"])
    if train_positives == 0:
        raise UserError(
            f"no positives in the train split: no walk there moved {opt.window_s} s at >= {opt.min_speed_mps} m/s "
            f"and then {opt.horizon_m:g} m straight ahead (check telemetry.csv speeds, or --window-s / --min-speed-mps / --horizon)"
        )
    train_hand = np.concatenate([p.hand_label for p in parts["train"]])
    hand_positives, hand_negatives = int((train_hand == 1).sum()), int((train_hand == 0).sum())
    if not hand_positives or not hand_negatives:  # the GAN stages need none: built, but `train all` refuses it
        both = "walks with frames of both (labels.csv source=hand, or a truth.csv that holds both)"
        if opt.hand_per_class == 0:
            how = f"--hand-per-class N samples them from the walks' truth.csv, where they have {both}"
        elif opt.split_by == "time":
            how = f"give it {both}"
        else:
            how = f"give the train split {both}: more walks, or another --seed"
        log.warning("%s: the train split's hand labels hold %d traversable and %d untraversable frames: `walkaid train all` "
                    "will refuse this dataset (its classifier needs both classes); %s",
                    out_dir, hand_positives, hand_negatives, how)
    meta = {
        "view": None if view.whole else {"fov_deg": view.fov_deg, "pitch_deg": view.pitch_deg},
        "hazard_types": hazard_types,
        "buildings": {s: sorted({p.walk.meta.building for p in per_walk if p.split == s}) for s in SPLITS},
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
    return write_dataset(
        out_dir, parts, size=opt.size, channels=channels, layout="stereo" if channels == 6 else "mono",
        with_depth=opt.depth, meta=meta, progress=opt.progress,
    )
