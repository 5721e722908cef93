"""``walkaid run``: the live aid (its benchmarks are ``walkaid bench live`` and ``bench soak``)."""

from __future__ import annotations

import argparse
import logging

log = logging.getLogger(__name__)

RUN_HELP = """\
Run the aid: read the camera about three times a second, judge the way ahead with the
exported GONet+T model, and warn with sounds (see sounds/README.md for what each means).

camera.device in the config may also be a video file, a folder of images (3 per second) or
a recorded walk folder, played as if it were the camera (the same inputs as `walkaid replay`).
It refuses to start when no audible sound output opens (unless audio.backend is recording, for
tests), with an untrained model, and with a --record folder it could not write. Ctrl-C or SIGTERM stops cleanly at any point, start-up
included. Exit codes: 0 done, 2 a problem you can fix (missing model, unusable camera or sound
output, bad config, a damaged video: one line says which), 130 Ctrl-C (SIGINT), 143 SIGTERM.
"""


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "run",
        help="run the live aid (camera -> model -> warning sounds)",
        description=RUN_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", metavar="FILE", help="walkaid YAML config (default: built-in defaults; `walkaid config default` writes one)")
    parser.add_argument("--record", metavar="DIR", help="also save the walk (frames, p, state, sounds) as a recorded walk in DIR (must not exist or be empty)")
    parser.add_argument("--model", metavar="FILE", help="exported model file (overrides model.path)")
    parser.add_argument("--camera", metavar="DEVICE", help="camera index, /dev/videoN, stream URL, video file, image folder or walk folder (overrides camera.device)")
    parser.add_argument("--max-ticks", type=int, metavar="N", help="stop after N loop ticks (default: run until stopped)")
    parser.add_argument("--allow-untrained", action="store_true",
                        help="run a model made by `walkaid export --untrained` (plumbing tests only: its warnings mean nothing)")
    parser.set_defaults(func=run_command)


def _load(args):
    from walkaid.config import load_config

    camera = None if args.camera is None else int(args.camera) if args.camera.isdigit() else args.camera
    config = load_config(args.config, camera_device=camera)  # --camera in place of the config's: its device not checked
    if args.model:
        config.model.path = args.model
    if args.max_ticks is not None and args.max_ticks < 1:
        from walkaid.errors import UserError

        raise UserError(f"--max-ticks must be >= 1, got {args.max_ticks}")
    return config


def run_command(args) -> int:
    config = _load(args)
    if args.record is not None and not args.record.strip():  # "" would record nothing, without a word
        from walkaid.errors import UserError

        raise UserError("--record '': empty; name the folder to record the walk in")
    if args.record:  # before the camera, the model and the sound open: a guided walk must not be lost to a typo
        from walkaid.runtime.recording import check_record_dir

        check_record_dir(args.record)
    if not (getattr(args, "verbose", 0) or getattr(args, "quiet", 0)):
        logging.getLogger().setLevel(config.logging.level)
    from walkaid.runtime.live import run_live

    return run_live(config, record_dir=args.record, max_ticks=args.max_ticks, allow_untrained=args.allow_untrained)
