"""``walkaid simulate``: simulated walks through procedural buildings, a contact sheet (its speed: ``walkaid bench simulate``)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from walkaid.data.sim import WALKERS
from walkaid.errors import UserError, finite_float
from walkaid.outdir import check_writable_dir, require_empty_dir, require_new_file
from walkaid.horizon import HORIZON_M, HORIZON_RANGE_M

log = logging.getLogger(__name__)

FPS_RANGE = (0.5, 30.0)
HEIGHT_RANGE_M = (0.2, 2.0)
PITCH_RANGE_DEG = (-45.0, 45.0)
SIZE_RANGE_PX = (32, 1024)
MAX_SECONDS = 3600.0


def register(subparsers) -> None:
    """Add the ``simulate`` subcommand."""
    p = subparsers.add_parser(
        "simulate",
        help="render simulated walks through procedural buildings (fisheye, ground truth)",
        description=(
            "Render a walk through a procedurally generated indoor building, seen through a "
            "180-degree equidistant fisheye, with telemetry and per-frame ground truth (truth.csv). "
            "Also: --contact-sheet draws one frame of every hazard type (rendering speed: `walkaid bench simulate`)."
        ),
    )
    p.add_argument("--out", type=Path, help="walk folder to write (must not exist, or be empty)")
    p.add_argument("--seed", type=int, default=1, help="building and walk seed (default 1)")
    p.add_argument("--walk-seed", type=int, default=None,
                   help="another walk (start and route) through the building of --seed, e.g. a guided walk for "
                        "`walkaid adapt` (default: --seed)")  # fmt: skip
    p.add_argument("--seconds", type=finite_float, default=60.0, help="walk length in seconds (default 60)")
    p.add_argument("--fps", type=finite_float, default=3.0, help="frames per second (default 3, as GONet+T runs)")
    p.add_argument("--size", type=int, default=256, help="lens image size in pixels (default 256)")
    p.add_argument("--camera-height", type=finite_float, default=1.0, dest="camera_height_m",
                   help="lens height in metres: 0.46 robot, 1.0 belt (default), 1.3 hand")
    p.add_argument("--camera-pitch", type=finite_float, default=0.0, dest="camera_pitch_deg",
                   help="lens pitch in degrees, > 0 up, < 0 down (default 0: level)")
    p.add_argument("--stereo", action="store_true", help="two lenses 0.115 m apart, frames side by side (stereo-sbs)")
    p.add_argument("--depth", action="store_true", help="also write depth.npy (float16 metres along the ray; mono only)")
    p.add_argument("--no-sway", action="store_true", help="hold the camera steady (no gait bob and sway)")
    p.add_argument("--walker", choices=WALKERS, default="wearer",
                   help="who walks: wearer (default; the aid's user: steady pace, finds hazards with a cane) or sighted "
                        "(walks up to hazards and stops, as in the paper's data collection; for training data)")
    p.add_argument("--horizon", type=finite_float, default=HORIZON_M, dest="distance_m",
                   help=f"ground truth: something this close ahead in the walking corridor makes the frame not "
                        f"traversable (m, default {HORIZON_M:g}: the warning horizon, see walkaid/horizon.py)")
    p.add_argument("--corridor-width", type=finite_float, default=0.8, dest="corridor_width_m",
                   help="ground truth: walking corridor width (m, default 0.8 = shoulders 0.6 + margin)")
    p.add_argument("--png", action="store_true", help="write lossless frames/NNNNNN.png instead of video.mp4 (an mp4 is "
                   "readable only once closed: a process killed outright keeps none of it; PNG frames survive)")
    p.add_argument("--contact-sheet", type=Path, metavar="PNG",
                   help="write a PNG with one frame of every hazard type and several building styles")
    p.set_defaults(func=_simulate)


def _check(args: argparse.Namespace) -> None:
    """One clear line for each bad input; nothing is written before all of them pass."""
    if not FPS_RANGE[0] <= args.fps <= FPS_RANGE[1]:
        raise UserError(f"--fps must be between {FPS_RANGE[0]} and {FPS_RANGE[1]}, got {args.fps}")
    if not SIZE_RANGE_PX[0] <= args.size <= SIZE_RANGE_PX[1] or args.size % 2:
        raise UserError(f"--size must be an even number of pixels from {SIZE_RANGE_PX[0]} to {SIZE_RANGE_PX[1]}, got {args.size}")
    if not HEIGHT_RANGE_M[0] <= args.camera_height_m <= HEIGHT_RANGE_M[1]:
        raise UserError(f"--camera-height must be {HEIGHT_RANGE_M[0]} to {HEIGHT_RANGE_M[1]} m, got {args.camera_height_m}")
    if not PITCH_RANGE_DEG[0] <= args.camera_pitch_deg <= PITCH_RANGE_DEG[1]:
        raise UserError(f"--camera-pitch must be {PITCH_RANGE_DEG[0]} to {PITCH_RANGE_DEG[1]} degrees, got {args.camera_pitch_deg}")
    if not HORIZON_RANGE_M[0] <= args.distance_m <= HORIZON_RANGE_M[1]:
        raise UserError(f"--horizon must be {HORIZON_RANGE_M[0]} to {HORIZON_RANGE_M[1]} m, got {args.distance_m:g}")
    if not 0.3 <= args.corridor_width_m <= 2.0:
        raise UserError(f"--corridor-width must be 0.3 to 2.0 m, got {args.corridor_width_m}")
    for flag, seed in (("--seed", args.seed), ("--walk-seed", args.walk_seed)):
        if seed is not None and seed < 0:
            raise UserError(f"{flag} must be >= 0, got {seed}")
    if args.contact_sheet is not None:
        if args.out is not None:  # found by a tester: --out was dropped without a word
            raise UserError("--contact-sheet draws one image of every hazard type and writes no walk: give --out or "
                            "--contact-sheet, not both")
        if args.contact_sheet.suffix.lower() != ".png":
            raise UserError(f"--contact-sheet must name a .png file, got {args.contact_sheet}")
        require_new_file(args.contact_sheet, "--contact-sheet")
        return
    if args.out is None:
        raise UserError("--out DIR is required (or --contact-sheet PNG)")
    if not 0 < args.seconds <= MAX_SECONDS:
        raise UserError(f"--seconds must be > 0 and at most {MAX_SECONDS:.0f}, got {args.seconds}")
    if args.seconds * args.fps < 1:
        raise UserError(f"--seconds {args.seconds} at --fps {args.fps} is less than one frame")
    require_empty_dir(args.out, "a walk is never written over", flag="--out")
    check_writable_dir(args.out)
    if args.stereo and args.depth:
        raise UserError("--depth is for mono walks (the RGB-D baseline); leave out --stereo or --depth")


def _remove_unfinished(folder: Path, keep_folder: bool) -> None:
    """What a walk stopped before its first frame left in ``folder`` (which was new or empty)."""
    import shutil

    if keep_folder:
        for child in folder.iterdir():
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
    else:
        shutil.rmtree(folder, ignore_errors=True)


def _simulate(args: argparse.Namespace) -> int:
    _check(args)
    from walkaid.data.sim.simulate import SimSettings, simulate_walk
    from walkaid.data.sim.truth import TruthSettings

    if args.contact_sheet is not None:
        from walkaid.data.sim.contact_sheet import write_contact_sheet

        path = write_contact_sheet(args.contact_sheet, size_px=args.size, seed=args.seed)
        print(f"wrote {path}")
        return 0
    settings = SimSettings(
        seconds=args.seconds, fps=args.fps, size_px=args.size, camera_height_m=args.camera_height_m,
        camera_pitch_deg=args.camera_pitch_deg, sway=not args.no_sway, stereo=args.stereo, depth=args.depth,
        video="png" if args.png else "mp4", walker_mode=args.walker,
        truth=TruthSettings(distance_m=args.distance_m, corridor_width_m=args.corridor_width_m),
    )
    from tqdm import tqdm

    total = max(1, int(args.seconds * args.fps + 1e-9))
    existed = Path(args.out).exists()  # empty, by _check
    written = [0]

    def progress(done, _total):
        written[0] = done
        bar.update(1)

    try:
        with tqdm(total=total, unit="frame", disable=None, desc="simulate") as bar:
            out = simulate_walk(args.out, args.seed, settings, progress=progress, walk_seed=args.walk_seed)
    except KeyboardInterrupt:  # found by a helper: a walk stopped early was left unreadable, without a word
        if written[0] == 0:
            _remove_unfinished(Path(args.out), keep_folder=existed)
            print(f"simulate: stopped before any frame was written; {args.out} was removed" if not existed else
                  f"simulate: stopped before any frame was written; {args.out} was emptied again", file=sys.stderr)
        else:
            print(f"simulate: stopped after {written[0]} of {total} frames: {args.out} holds them (a walk cut short; "
                  "replay says it was not finished)", file=sys.stderr)
        raise
    walk = "" if args.walk_seed is None else f", walk seed {args.walk_seed}"
    print(f"wrote {out} ({total} frames, seed {args.seed}{walk})")
    return 0
