"""``walkaid run``: the live aid (and its benchmark and directional-cue measurement)."""

from __future__ import annotations

import argparse
import logging

log = logging.getLogger(__name__)

RUN_HELP = """\
Run the aid: read the camera about three times a second, judge the way ahead with the
exported GONet+T model, and warn with sounds (see sounds/README.md for what each means).

camera.device in the config may also be a video file or a recorded walk folder, played as
if it were the camera. It refuses to start when no audible sound output opens (unless
audio.backend is recording, for tests). Ctrl-C or SIGTERM stops cleanly at any point, start-up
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
    parser.add_argument("--camera", metavar="DEVICE", help="camera index, /dev/videoN, video file or walk folder (overrides camera.device)")
    parser.add_argument("--max-ticks", type=int, metavar="N", help="stop after N loop ticks (default: run until stopped)")
    parser.add_argument("--bench", action="store_true", help="measure latency, CPU and memory with a synthetic camera and the model, then exit")
    parser.add_argument("--bench-seconds", type=float, default=20.0, metavar="S", help="--bench: how long to run in real time (default 20)")
    parser.add_argument("--soak", type=float, metavar="MINUTES",
                        help="run the loop this long against a flickering fake camera and a sound output that stalls "
                        "twice; print ticks on time, memory growth and the stalls logged, then exit")
    parser.add_argument(
        "--measure-pan", nargs="+", metavar="WALK",
        help="replay simulated walks and report how often the directional cue points to the hazard's side "
        "(switch audio.directional_cue on only if >= 80%%)",
    )
    parser.set_defaults(func=run_command)


def _load(args):
    from walkaid.config import load_config

    config = load_config(args.config)
    if args.model:
        config.model.path = args.model
    if args.camera is not None:
        config.camera.device = int(args.camera) if args.camera.isdigit() else args.camera
    if args.max_ticks is not None and args.max_ticks < 1:
        from walkaid.errors import UserError

        raise UserError(f"--max-ticks must be >= 1, got {args.max_ticks}")
    return config


def run_command(args) -> int:
    config = _load(args)
    if not (getattr(args, "verbose", 0) or getattr(args, "quiet", 0)):
        logging.getLogger().setLevel(config.logging.level)
    if args.measure_pan:
        from walkaid.runtime.direction import PAN_REQUIRED_ACCURACY, measure_pan

        result = measure_pan(args.measure_pan, config, model_path=config.model.path)
        if not result.hazard_sounds:
            print(f"{result.walks} walk(s): no hazard sound played with an off-centre hazard ahead: nothing to score")
            return 0
        verdict = "switch it on" if result.recommend_on else "leave it off"
        print(f"{result.walks} walk(s), {result.hazard_sounds} hazard sounds with an off-centre hazard: pan pointed "
              f"to the hazard's side {100 * result.accuracy:.1f}% of the time "
              f"(needs {100 * PAN_REQUIRED_ACCURACY:.0f}%): {verdict} (audio.directional_cue)")
        return 0
    if args.soak is not None:
        from walkaid.runtime.soak import format_soak, run_soak

        if not args.soak > 0:
            from walkaid.errors import UserError

            raise UserError(f"--soak must be a positive number of minutes, got {args.soak}")
        print(format_soak(run_soak(config, seconds=60 * args.soak)))
        return 0
    if args.bench:
        from walkaid.runtime.bench import format_report, run_bench

        print(format_report(run_bench(config, seconds=args.bench_seconds)))
        return 0
    from walkaid.runtime.live import run_live

    return run_live(config, record_dir=args.record, max_ticks=args.max_ticks)
