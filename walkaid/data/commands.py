"""CLI for recorded walks and datasets: ``walkaid annotate`` and ``walkaid dataset ...``.

(``walkaid simulate`` lives in :mod:`walkaid.data.sim_commands`, listed in walkaid/cli.py.) Heavy imports stay inside
the handlers so ``walkaid --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from walkaid.errors import UserError, finite_float


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "annotate",
        help="label a recorded walk's traversable frames from the walker's speed",
        description="The GONet rule: if the walker moved continuously for --window-s at >= --min-speed-mps, "
        "the frame in the middle of that interval is positive (traversable), provided the walker then went on "
        "straight ahead for the warning horizon (--horizon). Other frames stay unlabelled; hand labels already "
        "in labels.csv are kept and win. Writes labels.csv with source=auto, and prints the share of positives "
        "that the simulator's truth calls blocked.",
    )
    p.add_argument("walk", nargs="+", metavar="WALK", help="recorded walk folder(s)")
    _add_speed_rule(p)
    _add_horizon(p)
    p.set_defaults(func=_annotate)

    p = subparsers.add_parser("dataset", help="build, import and inspect training datasets",
                              description="Training datasets (docs/architecture.md, 'Dataset').")
    sub = p.add_subparsers(dest="dataset_command", metavar="SUBCOMMAND", required=True)
    p.set_defaults(func=lambda args: p.print_help())

    b = sub.add_parser(
        "build", help="recorded walks → a dataset folder",
        description="Preprocess recorded walks into train/val/test arrays, split by building (walk.yaml "
        "'building'; no building in two splits). Positives come from the speed rule; a small hand-labelled "
        "set comes from labels.csv (source=hand) and, for simulated walks, is sampled from truth.csv.",
    )
    b.add_argument("--walks", nargs="+", required=True, metavar="WALK", help="recorded walk folders")
    b.add_argument("--out", required=True, help="new (or empty) output folder; never overwritten")
    b.add_argument("--size", type=int, default=128, help="image side in pixels (default 128)")
    b.add_argument("--hand-per-class", type=int, default=400, help="hand-labelled frames per class and split (default 400)")
    b.add_argument("--seed", type=int, default=0, help="seed for the split and the hand-label sample")
    b.add_argument("--val-fraction", type=finite_float, default=0.15, help="share of buildings for validation (default 0.15, at least one)")
    b.add_argument("--test-fraction", type=finite_float, default=0.15, help="share of buildings for test (default 0.15, at least one)")
    b.add_argument("--split-by", choices=("building", "walk", "time"), default="building",
                   help="building (default); walk: the fallback when there are fewer than 3 buildings (frames of "
                   "one building may then appear in two splits); time: each walk cut into train, val and test by "
                   "time (for trying one walk; neighbouring frames leak across the cuts)")
    _add_speed_rule(b)
    _add_horizon(b)
    b.add_argument("--view-fov", type=finite_float, default=180.0, dest="view_fov_deg", metavar="DEG",
                   help="the part of the fisheye the network sees: this many degrees across (default 180: the whole lens)")
    b.add_argument("--view-pitch", type=finite_float, default=0.0, dest="view_pitch_deg", metavar="DEG",
                   help="... with its axis this many degrees below the lens axis (default 0); the model file records the view")
    b.add_argument("--depth", action="store_true", help="also store depth.npy (mono walks with depth, RGB-D baseline)")
    b.add_argument("--config", help="walkaid config whose fisheye section sets rotation and masking (the walks set the circle)")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=_build)

    g = sub.add_parser("import-gonet", help="the released GONet dataset → a dataset folder",
                       description="SRC holds hand_labelled_dataset/data_{train,vali,test}_annotation/{positive,negative}_{L,R}/ "
                       "and whole_dataset/data_{train,vali,test}/{positive,unlabel}_{L,R}/ (128x128 images, already cropped).")
    _add_import_args(g)
    g.add_argument("--mono", action="store_true", help="left camera only (3 channels) even if _R folders exist")
    g.set_defaults(func=_import_gonet)

    f = sub.add_parser("import-folders", help="<env>/free, <env>/blocked image folders → a dataset folder",
                       description="SRC/<env>/free/*.jpg and SRC/<env>/blocked/*.jpg (e.g. JetBot collision-avoidance data); "
                       "environments play the role of buildings in the split.")
    _add_import_args(f)
    f.add_argument("--seed", type=int, default=0, help="seed for the split by environment")
    f.add_argument("--val-fraction", type=finite_float, default=0.15, help="share of environments for validation (at least one)")
    f.add_argument("--test-fraction", type=finite_float, default=0.15, help="share of environments for test (at least one)")
    f.add_argument("--no-free-as-positive", action="store_true",
                   help="do not use the train split's free images as the GAN's positive set")
    f.set_defaults(func=_import_folders)

    i = sub.add_parser("info", help="what a dataset folder holds")
    i.add_argument("dir", metavar="DIR")
    i.set_defaults(func=_info)

    c = sub.add_parser("find-circle", help="find the fisheye circle in an image; prints the fisheye config lines",
                       description="Find the fisheye circle in one frame of the camera (a well-lit view, the lens uncovered) "
                       "and print the config's fisheye: lines that place it. `walkaid run`, replay and adapt warn when "
                       "frames are lit outside the configured circle; this measures the circle to configure.")
    c.add_argument("image", metavar="IMAGE", help="one frame of the camera, as an image file (.jpg, .png, ...)")
    c.add_argument("--lens", choices=("single", "dual-left", "dual-right"), default="single",
                   help="which lens of the frame to measure: single = one fisheye fills the frame (default); "
                        "dual-left / dual-right = a half of a side-by-side dual fisheye frame")
    c.set_defaults(func=_find_circle)


def _add_import_args(g: argparse.ArgumentParser) -> None:
    g.add_argument("src", metavar="SRC")
    g.add_argument("--out", required=True, help="new (or empty) output folder; never overwritten")
    g.add_argument("--size", type=int, default=128, help="image side in pixels (default 128)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_speed_rule(parser) -> None:
    from walkaid.data.annotate import MIN_SPEED_MPS, WINDOW_S

    parser.add_argument("--window-s", type=finite_float, default=WINDOW_S,
                        help=f"speed rule: how long the walker must keep moving, seconds (default {WINDOW_S:g})")
    parser.add_argument("--min-speed-mps", type=finite_float, default=MIN_SPEED_MPS,
                        help=f"speed rule: the slowest speed that counts as moving, m/s (default {MIN_SPEED_MPS:g})")


def _add_horizon(parser) -> None:
    from walkaid.horizon import HORIZON_M

    parser.add_argument("--horizon", type=finite_float, default=HORIZON_M, dest="horizon_m", metavar="M",
                        help=f"the warning horizon, m: labels are about the walking corridor this far ahead "
                             f"(default {HORIZON_M:g}, see walkaid/horizon.py)")


def _check_horizon(args: argparse.Namespace) -> None:
    from walkaid.horizon import HORIZON_RANGE_M

    if not HORIZON_RANGE_M[0] <= args.horizon_m <= HORIZON_RANGE_M[1]:
        raise UserError(f"--horizon must be {HORIZON_RANGE_M[0]} to {HORIZON_RANGE_M[1]} m, got {args.horizon_m:g}")


def _annotate(args: argparse.Namespace) -> int:
    from walkaid.data.annotate import annotate_walk, check_speed_rule

    check_speed_rule(args.window_s, args.min_speed_mps)
    _check_horizon(args)
    for walk in args.walk:
        r = annotate_walk(walk, args.window_s, args.min_speed_mps, args.horizon_m)
        blocked = "" if r.truth_blocked_share is None else (
            f" ({100 * r.truth_blocked_share:.1f}% of them blocked by the truth, against {100 * r.walk_blocked_share:.1f}% "
            "if every frame were certified"
            + (f"; {100 * r.certified_share:.0f}% of the traversable frames certified)" if r.certified_share is not None else ")"))
        print(f"{walk}: {r.frames} frames: {r.positive} positive (auto){blocked}, {r.hand} hand-labelled kept, "
              f"{r.model} model-labelled kept, {r.unlabelled} unlabelled -> {r.labels_path}")
    return 0


def _build(args: argparse.Namespace) -> int:
    from walkaid.data.build import BuildOptions, build_dataset
    from walkaid.data.dataset import describe, load_dataset

    fisheye = None
    if args.config:
        from walkaid.config import load_config

        fisheye = load_config(args.config).fisheye
    options = BuildOptions(
        size=args.size, hand_per_class=args.hand_per_class, seed=args.seed, val_fraction=args.val_fraction,
        test_fraction=args.test_fraction, split_by=args.split_by, window_s=args.window_s,
        min_speed_mps=args.min_speed_mps, horizon_m=args.horizon_m, depth=args.depth, progress=not args.no_progress,
        view_fov_deg=args.view_fov_deg, view_pitch_deg=args.view_pitch_deg,
    )
    _check_horizon(args)
    build_dataset(args.walks, args.out, options, fisheye=fisheye)
    print(describe(load_dataset(args.out)))
    return 0


def _import_gonet(args: argparse.Namespace) -> int:
    from walkaid.data.dataset import describe, load_dataset
    from walkaid.data.importers import import_gonet

    import_gonet(args.src, args.out, size=args.size, mono=args.mono, progress=not args.no_progress)
    print(describe(load_dataset(args.out)))
    return 0


def _import_folders(args: argparse.Namespace) -> int:
    from walkaid.data.dataset import describe, load_dataset
    from walkaid.data.importers import import_folders

    import_folders(args.src, args.out, size=args.size, seed=args.seed, val_fraction=args.val_fraction,
                   test_fraction=args.test_fraction, free_as_positive=not args.no_free_as_positive,
                   progress=not args.no_progress)
    print(describe(load_dataset(args.out)))
    return 0


def _info(args: argparse.Namespace) -> int:
    from walkaid.data.dataset import describe, load_dataset

    print(describe(load_dataset(args.dir)))
    return 0


def _find_circle(args: argparse.Namespace) -> int:
    from walkaid.data.fisheye import find_fisheye_circle, lens_rect
    from walkaid.data.image_files import read_image

    if not Path(args.image).is_file():
        raise UserError(f"{args.image}: no such image file" if not Path(args.image).exists()
                        else f"{args.image}: a folder; name one frame of the lens, e.g. a .png or .jpg")
    image = read_image(Path(args.image))  # a damaged file or a JPEG cut short: one line naming it
    x0, y0, w, h = lens_rect(args.lens, image.shape[:2])
    cx, cy, r = find_fisheye_circle(image[y0 : y0 + h, x0 : x0 + w])
    print(f"# {Path(args.image).name}: circle found in the {args.lens} lens image ({w}x{h})")
    if args.lens == "single" and 1.8 <= w / h <= 2.2:
        print("# a 2:1 frame: two fisheyes side by side? --lens dual-left (or dual-right) measures one of them")
    print(f"fisheye:\n  lens: {args.lens}\n  center_x_px: {cx:.1f}\n  center_y_px: {cy:.1f}\n  radius_px: {r:.1f}")
    return 0
