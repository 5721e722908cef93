"""``walkaid replay``, ``walkaid demo``, ``walkaid tune`` and ``walkaid tune-pan``."""

from __future__ import annotations

import argparse
import logging

from walkaid.errors import finite_float

log = logging.getLogger(__name__)

REPLAY_HELP = """\
Run a recorded walk, a plain video or a folder of images through the same loop as
`walkaid run` (a virtual clock instead of the wall clock, so as fast as the CPU allows) and
write, in --out: timeline.csv, events.jsonl, audio.wav (what the wearer would have heard),
annotated.mp4, report.html with timeline.png, and summary.json. With ground truth (a
simulated walk's truth.csv, or a caregiver's hazards.csv in a recorded walk) the report scores
every hazard encounter and false alarm.

timeline.csv and events.jsonl are byte-identical for the same input, config and model; the
machine-dependent speed figures are in timings.json and summary.json. Bad input (an unreadable
or truncated video, an empty folder, labels that do not match the video) is one error line,
exit 2; what was already written is kept and summary.json says "partial": true and why.
"""

DEMO_HELP = """\
Simulate a 2-minute walk at belt height through a building the model never saw (the default
seed's holds one hazard and a wall met head-on; cached after the first run), replay it with the
shipped model and print what the aid would have done: hazards warned, lead times, false alarms,
and where the report is. Needs no camera and no sound card.
"""

TUNE_HELP = """\
For caregivers: find hysteresis settings for a wearer's walks. The model runs once per walk
(p(t) is cached); the warning settings are then swept without re-running it. Prints the
trade-off between missed hazards, lead time and false alarms, draws it next to the snippet,
and writes the recommended `hysteresis:` section as YAML (paste it into the config; it passes
`walkaid config check`). The walks need ground truth: a simulated walk's truth.csv, or a caregiver's
hazards.csv (start_s,end_s,what per hazard met: when it came into the way and when the wearer was 1 m
from it) in a recorded walk's folder.
"""

TUNE_PAN_HELP = """\
For caregivers: should audio.directional_cue be on? Replays simulated walks through the
live loop with the cue on, and counts how often the hazard sound was panned to the side the
hazard was on (truth.csv; hazards within 10 degrees of straight ahead are not counted).
Switch the cue on only if it points the right way at least 80% of the time. Writes nothing.
"""


def register(subparsers) -> None:
    replay = subparsers.add_parser("replay", help="a recorded walk or video through the aid, into a report",
                                   description=REPLAY_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    replay.add_argument("input", metavar="INPUT", help="recorded walk folder, video file, or folder of images")
    replay.add_argument("--config", metavar="FILE", help="walkaid YAML config (default: built-in defaults)")
    replay.add_argument("--model", metavar="FILE", help="exported model file (overrides model.path)")
    replay.add_argument("--out", metavar="DIR", required=True, help="output folder (must not exist or be empty, unless --force)")
    replay.add_argument("--force", action="store_true", help="write into a non-empty --out, replacing earlier replay files")
    replay.add_argument("--realtime", action="store_true", help="pace like live use instead of as fast as possible")
    replay.add_argument("--fps", type=finite_float, metavar="HZ", help="frame rate of an image folder (default 3) or a video (default: its own)")
    replay.add_argument("--no-video", action="store_true", help="skip annotated.mp4 (faster; the report then has no thumbnails)")
    replay.set_defaults(func=replay_command)

    demo = subparsers.add_parser("demo", help="simulate a walk and replay it with the shipped model (no camera, no sound card)",
                                 description=DEMO_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    demo.add_argument("--model", metavar="FILE", help="exported model file (default: the config default, models/gonet-t.fp32.pt)")
    demo.add_argument("--seed", type=int, default=1, help="simulator seed (default 1)")
    demo.add_argument("--seconds", type=finite_float, default=120.0, help="length of the simulated walk, seconds (default 120)")
    demo.add_argument("--out", metavar="DIR", help="report folder (default: demo-report-<seed> in the cache folder)")
    demo.set_defaults(func=demo_command)

    tune = subparsers.add_parser("tune", help="find warning settings for a wearer's walks (writes a config snippet)",
                                 description=TUNE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_walks_config_model(tune, walks_help="walk folders with truth.csv or hazards.csv")
    target = tune.add_mutually_exclusive_group()
    # default None, not 0: argparse takes a value equal to the default as not given, so
    # "--max-missed 0 --max-false-alarms 1" would pass the exclusive group; 0 is filled in below.
    target.add_argument("--max-missed", type=int, default=None, metavar="N",
                        help="missed hazards allowed over all walks (default 0); then the fewest false alarms")
    target.add_argument("--max-false-alarms", type=finite_float, metavar="PER_10MIN",
                        help="false alarms allowed per 10 min of clear walking (and at most 10%% of it UNSAFE); "
                             "then the fewest missed hazards")
    tune.add_argument("--out", metavar="FILE", required=True, help="the YAML snippet to write (a .png of the trade-off goes beside it)")
    tune.add_argument("--force", action="store_true", help="replace an existing --out")
    tune.set_defaults(func=tune_command)

    pan = subparsers.add_parser("tune-pan", help="measure whether the directional cue points to the hazard's side",
                                description=TUNE_PAN_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_walks_config_model(pan, walks_help="simulated walk folders (truth.csv: the hazard's bearing)")
    pan.set_defaults(func=tune_pan_command)


def _add_walks_config_model(parser, walks_help: str) -> None:
    """The inputs of the offline experiments on walks with known hazards (tune, tune-pan)."""
    parser.add_argument("--walks", nargs="+", metavar="WALK", required=True, help=walks_help)
    parser.add_argument("--config", metavar="FILE", help="walkaid YAML config (its model, rate and audio settings are used)")
    parser.add_argument("--model", metavar="FILE", help="exported model file (overrides model.path)")


def _config(args):
    from walkaid.config import load_config

    config = load_config(getattr(args, "config", None))
    if getattr(args, "model", None):
        config.model.path = args.model
    return config


def replay_command(args) -> int:
    from walkaid.replay.replay import run_replay
    from walkaid.replay.report import console_summary

    summary = run_replay(args.input, args.out, _config(args), realtime=args.realtime, force=args.force,
                         video=not args.no_video, fps=args.fps)
    print(console_summary(summary, args.out))
    return 0


def demo_command(args) -> int:
    from walkaid.replay.demo import run_demo

    return run_demo(model_path=args.model, seed=args.seed, duration_s=args.seconds, out_dir=args.out)


def tune_command(args) -> int:
    from pathlib import Path

    from walkaid.errors import UserError
    from walkaid.replay.tune import run_tune

    if args.config and Path(args.out).exists() and Path(args.out).resolve() == Path(args.config).resolve():
        raise UserError(f"--out {args.out}: that is the --config being read, which the snippet would replace; "
                        "write the snippet to a new file and copy its lines into the config")
    max_missed = 0 if args.max_missed is None else args.max_missed
    return run_tune(args.walks, _config(args), out_path=args.out, max_missed=max_missed, force=args.force,
                    max_false_alarms=args.max_false_alarms)


def tune_pan_command(args) -> int:
    from walkaid.replay.pan import format_measurement, measure_pan

    config = _config(args)
    print(format_measurement(measure_pan(args.walks, config, model_path=config.model.path)))
    return 0
