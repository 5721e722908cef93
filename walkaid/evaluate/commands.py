"""`walkaid evaluate SUITE`: the paper's experiments, each writing results.md, results.json and PNGs.

    walkaid evaluate data-efficiency --run runs/cpu-mono --out docs/results/data-efficiency/
    walkaid evaluate mono            --run runs/cpu-mono --out docs/results/mono/ [--resnet50 PATH]
    walkaid evaluate stereo          --run RUN_STEREO [--mono-run RUN [--mono-data DIR]] [--rgbd-run RUN] --out docs/results/stereo/
    walkaid evaluate figures         --run runs/cpu-mono [--stereo-run RUN] --out docs/results/figures/
    walkaid evaluate real            --data /path/to/jetbot --out docs/results/real/
    walkaid evaluate warnings        --model models/gonet-t.fp32.pt --seeds 9001-9010 --out docs/results/warnings/
    walkaid evaluate adapt           --model models/gonet-t.fp32.pt --seeds 9001-9010 --out docs/results/adapt/
"""

from __future__ import annotations

import argparse
import shlex

from walkaid.errors import finite_float

SUITES = ("data-efficiency", "mono", "stereo", "figures", "real", "warnings", "adapt")


# What each suite is, for `walkaid evaluate --help` and its own --help.
_SUITE_HELP = {
    "data-efficiency": "Table I: accuracy against the number of labelled examples",
    "mono": "Table II: one camera, GONet against the baselines (autoencoder, latent search, CNN, ResNet)",
    "stereo": "Table III: stereo (GONet+S, +TS), the disparity baseline and RGB-D",
    "figures": "the paper's figures: I and I', saliency, prediction time series",
    "real": "leave-environments-out on an image-folder tree of real images, optionally adapted to each test environment",
    "warnings": "warned in time and false alarms on unseen simulated buildings, beside the truth and the "
                "always/never-warn floors",
    "adapt": "the warnings benchmark before and after `walkaid adapt` on a guided walk of each building",
}

_NO_PLOTS = {"adapt"}  # its per-building table is its figure


def _suite_arguments() -> dict[str, tuple[str, dict]]:
    """Every suite option: name -> (flag, add_argument keywords). Each suite's parser shows its own and
    hides the others, which it still parses so that :func:`apply_suite_options` can say whose they are."""
    return {
        "run": ("--run", dict(metavar="RUN", help="trained run folder (walkaid train all --out RUN)")),
        "data": ("--data", dict(metavar="DIR", help="dataset folder (default: the run's own)")),
        "seed": ("--seed", dict(type=int, help="seed of sampling and baseline training (default 0)")),
        "sizes": ("--sizes", dict(help="labelled set sizes, half positive (default: the paper's)")),
        "repeats": ("--repeats", dict(type=int, help="seeded repeats per size (default 3)")),
        "resnet50": ("--resnet50", dict(metavar="PATH", help="ImageNet ResNet-50 state dict (torchvision keys) for the "
                                                              "ResNet row")),
        "resnet152": ("--resnet152", dict(metavar="PATH", help="ImageNet ResNet-152 state dict (torchvision keys)")),
        "resnet_size": ("--resnet-size", dict(type=int, help="ResNet input side in px (default 224)")),
        "latent_steps": ("--latent-steps", dict(type=int, help="K: back-propagation steps of the latent search (default 100)")),
        "latent_frames": ("--latent-frames", dict(type=int, help="frames per split scored by the (slow) latent search "
                                                                  "(default 100)")),
        "baseline_minutes": ("--baseline-minutes", dict(type=finite_float, help="time box of each baseline trained from "
                                                                                 "scratch, min (default 5)")),
        "mono_run": ("--mono-run", dict(metavar="RUN", help="a mono run on the left images, for the GONet row")),
        "mono_data": ("--mono-data", dict(metavar="DIR", help="the stereo walks built again with the mono run's "
                                                               "--view-fov/--view-pitch, when its view is not the stereo "
                                                               "dataset's; the mono rows read its left images (the same "
                                                               "test frames)")),
        "rgbd_run": ("--rgbd-run", dict(metavar="RUN", help="a run on a 4-channel RGB-D dataset, for the RGB-D row")),
        "stereo_run": ("--stereo-run", dict(metavar="RUN", help="a GONet+TS run for the saliency maps")),
        "walk_seconds": ("--walk-seconds", dict(type=finite_float, help="length of each simulated walk, s (default 12)")),
        "folds": ("--folds", dict(type=int, help="k folds over environments (default 3)")),
        "image_size": ("--image-size", dict(type=int, help="model input side in px (default 32)")),
        "width": ("--width", dict(type=int, help="conv width w (default 16)")),
        "gan_steps": ("--gan-steps", dict(type=int, help="GAN optimizer steps per fold (default 4000; InvGen trains a "
                                                          "quarter as many): a fixed budget, so a rerun gives the same "
                                                          "figures")),
        "minutes": ("--minutes", dict(type=finite_float, help="optional time box of the whole suite's training, min, "
                                                               "shared by the folds (default: none); stages that reach it "
                                                               "stop early and the folds table says so")),
        "work": ("--work", dict(metavar="DIR", help="keep the fold datasets and runs here (default: a temporary folder); "
                                                    "a new or empty folder, or one an earlier run made: a rerun reuses "
                                                    "(and resumes) each fold's trained networks when the fold's data, "
                                                    "training config and training code are the same, and replaces the "
                                                    "rest")),
        "test_data": ("--test-data", dict(metavar="DIR", help="test on every environment of this tree (same layout), "
                                                               "after training on all of --data")),
        "adapt": ("--adapt", dict(action="store_true", help="also adapt GONet to each test environment on a seeded half "
                                                            "of its free images (--steps) and score the rest before and "
                                                            "after")),
        "model": ("--model", dict(metavar="FILE", help="exported model file (default: the config's model.path)")),
        "config": ("--config", dict(metavar="FILE", help="walkaid YAML config: its hysteresis, rate and audio settings "
                                                         "are used")),
        "seeds": ("--seeds", dict(metavar="A-B", help="simulator seeds, one building and walk each: A-B or A,B,C (keep "
                                                      "them apart from the seeds of training and tuning)")),
        "seconds": ("--seconds", dict(type=finite_float, help="length of each walk, s, 10 to 3600 (default 300)")),
        "camera_height": ("--camera-height", dict(type=finite_float, help="camera height, m, 0.2 to 2.0 (default 1.0: "
                                                                          "the belt; 1.3: the hand)")),
        "jobs": ("--jobs", dict(type=int, help="worker processes (default: one per core)")),
        "guided_seconds": ("--guided-seconds", dict(type=finite_float, help="length of each building's guided walk that "
                                                                            "is adapted on, s (default 180; a walk refused for "
                                                                            "too little clear walking is walked again, once, "
                                                                            "twice as long, at most 1800 s)")),
        "steps": ("--steps", dict(help="fine-tuning steps of each adaptation (default 400)")),
    }


# Where one suite reads an option otherwise: its own help.
_SUITE_HELP_FOR = {
    ("real", "data"): "the image-folder tree <environment>/{free,blocked}/*.jpg (one environment: one room and labeller)",
    ("real", "steps"): "with --adapt: fine-tuning steps of each adaptation (default 400), or candidates such as "
                       "400,800,1600, each fold choosing one on its validation environment",
}


# The two options every suite reads.
_COMMON_ARGUMENTS = {
    "out": ("--out", dict(metavar="DIR", help="output folder (required), e.g. docs/results/SUITE/: new, empty, or the "
                                              "results of an earlier run of the same command (other --out aside), "
                                              "which are regenerated in place")),
    "threads": ("--threads", dict(type=int, help="CPU threads of torch and OpenCV (default 1; the cores are shared)")),
}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="the paper's experiments (tables I-III, figures), the real-image test and the warnings benchmark",
        description="Run one evaluation suite and write OUT/results.md, OUT/results.json (every number, "
        "the seeds, the data fingerprints and the command that regenerates them) and, but for adapt, PNG plots.",
        epilog="`walkaid evaluate SUITE --help` lists the suite's own options.",
    )
    arguments = {**_suite_arguments(), **_COMMON_ARGUMENTS}
    # Every option is taken before the suite too (`walkaid evaluate --out DIR warnings ...`), unlisted there. No
    # option has a parser default (SUPPRESS), so one given before the suite is not overwritten by the suite's
    # parser, and _evaluate can tell an option given from one left out.
    for name, (flag, kwargs) in arguments.items():
        p.add_argument(flag, dest=name, **{**kwargs, "help": argparse.SUPPRESS, "default": argparse.SUPPRESS})
    suites = p.add_subparsers(dest="suite", metavar="SUITE", required=True)
    for suite, what in _SUITE_HELP.items():
        plots = "" if suite in _NO_PLOTS else " and PNG plots"
        s = suites.add_parser(suite, help=what, description=f"walkaid evaluate {suite}: {what}. Writes OUT/results.md"
                              f"{',' if plots else ' and'} OUT/results.json{plots}.")
        reads = ("out", "threads", *_OPTIONS[suite], *_NOT_IN_COMMAND.get(suite, ()))
        for name, (flag, kwargs) in arguments.items():
            shown = _SUITE_HELP_FOR.get((suite, name), kwargs["help"]) if name in reads else argparse.SUPPRESS
            s.add_argument(flag, dest=name, **{**kwargs, "help": shown, "default": argparse.SUPPRESS})
        s.set_defaults(func=_evaluate)



# The options each suite reads (for the "Regenerate:" line of its results).
_OPTIONS = {
    "data-efficiency": ("run", "data", "sizes", "repeats", "seed"),
    "mono": ("run", "data", "resnet50", "resnet152", "resnet_size", "latent_steps", "latent_frames", "baseline_minutes", "seed"),
    "stereo": ("run", "data", "mono_run", "mono_data", "rgbd_run", "seed"),
    "figures": ("run", "stereo_run", "walk_seconds", "seed"),
    "real": ("data", "test_data", "folds", "image_size", "width", "gan_steps", "minutes", "seed", "adapt", "steps"),
    "warnings": ("model", "config", "seeds", "seconds", "camera_height"),
    "adapt": ("model", "config", "seeds", "guided_seconds", "seconds", "camera_height", "steps"),
}
_NOT_IN_COMMAND = {"real": ("work",), "warnings": ("jobs",), "adapt": ("jobs",)}  # read, but the results do not depend on them
_SUITE_OPTIONS = sorted({name for names in (*_OPTIONS.values(), *_NOT_IN_COMMAND.values()) for name in names})
# Each suite option's default. The parser's is None, so that an option given can be told from one left out
# (an option another suite reads is refused even at its default value); _evaluate fills these in.
_DEFAULTS: dict[str, object] = {
    "seed": 0, "sizes": "100,200,400,800,1600,2400", "repeats": 3, "resnet_size": 224, "latent_steps": 100,
    "latent_frames": 100, "baseline_minutes": 5.0, "walk_seconds": 12.0, "folds": 3, "image_size": 32, "width": 16,
    "gan_steps": 4000, "seconds": 300.0, "camera_height": 1.0, "guided_seconds": 180.0, "steps": "400",
}


def apply_suite_options(args: argparse.Namespace) -> None:
    """Refuse an option that another suite reads, given to this one (it would be ignored without a word);
    then fill in the defaults of the options left out."""
    from walkaid.errors import UserError

    reads = (*_OPTIONS[args.suite], *_NOT_IN_COMMAND.get(args.suite, ()))
    for name in _SUITE_OPTIONS:
        if name not in reads and getattr(args, name) is not None and getattr(args, name) is not False:  # 0 is given
            flags = ", ".join(f"--{n.replace('_', '-')}" for n in reads)
            raise UserError(f"--{name.replace('_', '-')} does not apply to evaluate {args.suite} (it reads {flags}, --out, --threads)")
    if args.suite == "real" and not args.adapt and args.steps is not None:
        raise UserError("--steps applies to evaluate real only with --adapt (the fine-tuning steps of each adaptation)")
    for name, default in _DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, default)


# Written into --out when a suite starts (holding its command) and removed when its results.json is written: a
# run stopped before that left its mark, so the same command may go on there (a folder of someone's pictures may not).
IN_PROGRESS = ".walkaid-evaluate-in-progress"


def _what_it_computes(command: str) -> list[str]:
    """``command``'s words (as :func:`command_line` writes them: options that do not change the results,
    :data:`_NOT_IN_COMMAND`, left out) less its ``--out``; a command that cannot be read is one word."""
    try:
        words = shlex.split(command)
    except ValueError:  # a results.json edited by hand
        return [command]
    at = words.index("--out") if "--out" in words else len(words)
    return words[:at] + words[at + 2:]


def check_results_dir(out: str, suite: str, command: str | None = None) -> None:
    """--out must be new, empty, or an earlier run's results of ``command`` (their files replaced, any other
    file kept; --out itself may differ): never a folder of something else, nor the results of another
    command, which would be lost. A run stopped before its results.json left :data:`IN_PROGRESS` holding
    its command: the same command again goes on there (a folder holding only that mark is empty)."""
    import json
    from pathlib import Path

    from walkaid.errors import UserError
    from walkaid.evaluate.adapt_benchmark import FORMAT as ADAPT_FORMAT
    from walkaid.evaluate.warning_benchmark import FORMAT as WARNINGS_FORMAT
    from walkaid.outdir import is_empty_or_missing

    folder = Path(out)
    if is_empty_or_missing(folder) or not folder.is_dir():  # a file: check_writable_dir says so
        return
    try:
        earlier = json.loads((folder / "results.json").read_text())
    except (OSError, ValueError):
        earlier = None
    own_format = {"warnings": WARNINGS_FORMAT, "adapt": ADAPT_FORMAT}.get(suite)  # the other suites name theirs
    if isinstance(earlier, dict) and (earlier.get("suite") == suite or (own_format and earlier.get("format") == own_format)):
        theirs = earlier.get("command")
        if command is None or not isinstance(theirs, str) or _what_it_computes(theirs) == _what_it_computes(command):
            return
        raise UserError(f"--out {folder}: holds the results of `{theirs}`, which this command would replace "
                        "(regenerating in place takes that command; give a new folder, or move its results.json away)")
    try:
        stopped = (folder / IN_PROGRESS).read_text().strip()
    except (OSError, ValueError):
        stopped = None
    if earlier is None and [f.name for f in folder.iterdir()] == [IN_PROGRESS]:
        return  # a run that wrote nothing before it failed
    if earlier is None and stopped is not None and command is not None and _what_it_computes(stopped) == _what_it_computes(command):
        return
    if earlier is None and stopped == suite:  # the mark of a walkaid before session 35 held the suite's name only
        return
    raise UserError(f"--out {folder}: not empty, and not the results of an earlier `walkaid evaluate {suite}` "
                    "(which it would regenerate in place); give a new or empty folder")


def command_line(args: argparse.Namespace) -> str:
    """The command that regenerates these results (the suite's own options only)."""
    parts = ["walkaid", "evaluate", args.suite]
    for name in _OPTIONS[args.suite]:
        value = getattr(args, name)
        if args.suite == "real" and name == "steps" and not args.adapt:
            continue
        if value is True:
            parts.append(f"--{name.replace('_', '-')}")
        elif value is not None and value is not False:
            parts += [f"--{name.replace('_', '-')}", str(value)]
    return " ".join(shlex.quote(p) for p in parts + ["--out", str(args.out)])


def _evaluate(args: argparse.Namespace) -> int:
    from walkaid.config import MAX_THREADS
    from walkaid.errors import UserError
    from walkaid.outdir import check_writable_dir
    from walkaid.threads import use_threads

    for name in ("out", *_SUITE_OPTIONS):  # left out (no parser defaults: see register)
        if not hasattr(args, name):
            setattr(args, name, None)
    args.threads = 1 if getattr(args, "threads", None) is None else args.threads
    args.adapt = bool(args.adapt)
    if args.out is None:
        raise UserError(f"evaluate {args.suite} needs --out DIR: the folder for results.md, results.json and the plots")
    if not 1 <= args.threads <= MAX_THREADS:
        raise UserError(f"--threads must be 1 to {MAX_THREADS}, got {args.threads}")
    apply_suite_options(args)
    if args.seed < 0:
        raise UserError(f"--seed must be 0 or more, got {args.seed}")
    if args.suite in ("warnings", "adapt"):
        if not args.seeds:
            raise UserError(f"{args.suite} needs --seeds A-B: the simulator seeds of the unseen buildings, e.g. 9001-9010")
        if args.jobs is not None and args.jobs < 1:
            raise UserError(f"--jobs must be at least 1, got {args.jobs}")
    if args.suite == "real" and not args.data:
        raise UserError("real needs --data DIR: an image-folder tree <env>/free/*.jpg, <env>/blocked/*.jpg")
    command = command_line(args)
    check_results_dir(args.out, args.suite, command)
    check_writable_dir(args.out)  # now, not after an hour of work
    use_threads(args.threads)
    path = _run_suite(args, command)
    print(f"walkaid evaluate {args.suite}: wrote {path}")
    return 0


def _run_suite(args: argparse.Namespace, command: str) -> object:
    """Run the suite into --out, marked :data:`IN_PROGRESS` until it has written its results.

    A suite refusing its input before it wrote anything leaves --out as it found it."""
    from pathlib import Path

    from walkaid.errors import UserError
    from walkaid.outdir import atomic_write_text, make_dir

    made = not Path(args.out).exists()
    mark = make_dir(args.out) / IN_PROGRESS
    atomic_write_text(mark, command + "\n")
    try:
        path = _suite(args, command)
    except UserError:
        if [f.name for f in mark.parent.iterdir()] == [IN_PROGRESS]:
            mark.unlink()
            if made:
                mark.parent.rmdir()
        raise
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM: what is in --out may be half this run's, half an earlier one's
        exc.args = (f"{str(exc) or 'interrupted'}; --out {args.out} is marked unfinished ({IN_PROGRESS}): "
                    "the same command again regenerates it",)
        raise
    mark.unlink(missing_ok=True)
    return path


def _suite(args: argparse.Namespace, command: str) -> object:
    """The suite's own run; what it returns is the file it names as written."""
    if args.suite == "warnings":
        from walkaid.evaluate.warning_benchmark import parse_seeds, run_warnings

        path = run_warnings(args.model, args.out, command=command, seeds=parse_seeds(args.seeds), walk_duration_s=args.seconds,
                            camera_height_m=args.camera_height, config_path=args.config, jobs=args.jobs)
    elif args.suite == "adapt":
        from walkaid.evaluate.adapt_benchmark import run_adapt_benchmark
        from walkaid.evaluate.warning_benchmark import parse_seeds

        path = run_adapt_benchmark(args.model, args.out, command=command, seeds=parse_seeds(args.seeds),
                                   guided_s=args.guided_seconds, walk_duration_s=args.seconds, camera_height_m=args.camera_height,
                                   steps=_steps(args.steps, several=False), config_path=args.config, jobs=args.jobs)
    elif args.suite == "real":
        from walkaid.evaluate.real import run_real

        path = run_real(args.data, args.out, command=command, folds=args.folds, image_size=args.image_size,
                        width=args.width, gan_steps=args.gan_steps, minutes=args.minutes, seed=args.seed, work=args.work,
                        test_src=args.test_data, adapt=args.adapt,
                        adapt_steps=_steps(args.steps, several=True) if args.adapt else 400)
    elif args.suite == "data-efficiency":
        from walkaid.evaluate.data_efficiency import run_data_efficiency

        path = run_data_efficiency(args.run, args.data, args.out, command=command, sizes=_sizes(args.sizes),
                                   repeats=args.repeats, seed=args.seed)
    elif args.suite == "mono":
        from walkaid.evaluate.mono import run_mono

        path = run_mono(args.run, args.data, args.out, command=command, resnet50=args.resnet50, resnet152=args.resnet152,
                        resnet_size=args.resnet_size, latent_steps=args.latent_steps, latent_frames=args.latent_frames,
                        baseline_minutes=args.baseline_minutes, seed=args.seed)
    elif args.suite == "stereo":
        from walkaid.evaluate.stereo import run_stereo

        path = run_stereo(args.run, args.data, args.out, command=command, mono_run=args.mono_run, mono_data=args.mono_data,
                          rgbd_run=args.rgbd_run, seed=args.seed)
    else:
        from walkaid.evaluate.figures import run_figures

        path = run_figures(args.run, args.out, command=command, stereo_run=args.stereo_run,
                           walk_duration_s=args.walk_seconds, seed=args.seed)
    return path


def _steps(text: str, *, several: bool) -> int | list[int]:
    """--steps: one count of at least 1, or (``several``) a comma-separated list of them."""
    from walkaid.errors import UserError

    try:
        steps = [int(s) for s in text.split(",")]
    except ValueError:
        steps = []
    if not steps or any(s < 1 for s in steps) or (len(steps) > 1 and not several):
        allowed = "one count, or a comma-separated list of counts," if several else "one count"
        raise UserError(f"--steps must be {allowed} of at least 1, got {text!r}")
    return steps if several else steps[0]


def _sizes(text: str) -> list[int]:
    from walkaid.errors import UserError

    try:
        sizes = [int(s) for s in text.split(",")]  # an empty item ("2,,4") is refused, not skipped
    except ValueError:
        sizes = []
    if not sizes or any(s < 2 for s in sizes):
        raise UserError(f"--sizes must be a comma-separated list of integers >= 2, got {text!r}")
    return sizes
