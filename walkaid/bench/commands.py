"""CLI: ``walkaid bench {model,live,soak,preprocess,simulate}`` (heavy imports inside the handlers).

Every subcommand measures, prints a table and, with ``--json [OUT]``, gives the same figures
in the envelope of :mod:`walkaid.bench.report`. Bad arguments are refused before measuring.
"""

from __future__ import annotations

import argparse

from walkaid.bench.report import add_json_option, check_json_target, emit, envelope
from walkaid.errors import UserError, finite_float
from walkaid.resources import shipped_or_given

BENCH_HELP = """\
Measure and print; nothing here changes a file except --json OUT. Each subcommand prints its
figures (a table, or a line or two for preprocess and simulate); --json prints them as JSON instead,
--json OUT writes them there too, as {"bench", "settings", "results", "machine"}
(docs/architecture.md, "Benchmarks").
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    bench = subparsers.add_parser("bench", help="benchmarks: model speed, the live loop, a soak run, preprocessing, the simulator",
                                  description=BENCH_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = bench.add_subparsers(dest="bench_command", metavar="BENCHMARK", required=True)

    m = sub.add_parser("model", help="time an exported model: ms per frame, Hz, peak memory, against the fp32 reference",
                       description="Each row is measured in its own subprocess, so one row's memory never inflates another's; its "
                       "peak RSS includes the imports, measured alone on the line under the table for scale.")
    m.add_argument("model", metavar="FILE", type=shipped_or_given, help="exported model file")
    m.add_argument("--threads", type=int, default=1, help="CPU threads (default 1, as the aid runs)")
    m.add_argument("--frames", type=int, default=500, help="timed frames for the model (default 500)")
    m.add_argument("--reference-frames", type=int, default=100, help="timed frames for the fp32 reference; 0 skips it (default 100)")
    add_json_option(m)
    m.set_defaults(func=_model)

    live = sub.add_parser("live", help="the live loop in real time: capture-to-sound latency, CPU and memory",
                          description="Runs the live loop in real time with a synthetic camera, the configured model and "
                          "sound output (the recording backend if none opens), then a simulated hour for drift.")
    _add_config_args(live)
    live.add_argument("--seconds", type=finite_float, default=20.0, metavar="S",
                      help="how long to run in real time, seconds (default 20, at most a day)")
    add_json_option(live)
    live.set_defaults(func=_live)

    soak = sub.add_parser("soak", help="the live loop for minutes against a flickering camera and a stalling sound output",
                          description="Prints ticks on time, memory growth after the warm-up, and whether each of the "
                          "two sound-output stalls was logged and became a fault.")
    _add_config_args(soak)
    soak.add_argument("--minutes", type=finite_float, required=True, metavar="M",
                      help="how long to run in real time, minutes (at most a week)")
    add_json_option(soak)
    soak.set_defaults(func=_soak)

    pre = sub.add_parser("preprocess", help="time the fisheye preprocessing (ms per frame)")
    pre.add_argument("--width", type=int, default=1920, help="frame width, px (default 1920)")
    pre.add_argument("--height", type=int, default=960, help="frame height, px (default 960)")
    pre.add_argument("--size", type=int, help="output side, px (default 128)")
    pre.add_argument("--lens", choices=("single", "dual-left", "dual-right"), default="dual-left",
                     help="which lens of the frame is cut (default dual-left)")
    pre.add_argument("--layout", choices=("mono", "stereo-sbs"),
                     help="one view, or both lenses side by side for GONet+TS (default mono)")
    pre.add_argument("--model", metavar="FILE", type=shipped_or_given,
                     help="time what this exported model reads: its size, layout and view (the shipped default's "
                          "is a 70-degree view at 64 px); instead of --size and --layout")
    pre.add_argument("--frames", type=int, default=200, help="timed frames (default 200)")
    add_json_option(pre)
    pre.set_defaults(func=_preprocess)

    sim = sub.add_parser("simulate", help="the simulator's rendering speed (frames per second, mono and with depth)")
    sim.add_argument("--size", type=int, default=256, help="lens image size in pixels (default 256)")
    sim.add_argument("--frames", type=int, default=150, help="frames rendered for each of mono and mono + depth (default 150)")
    sim.add_argument("--seed", type=int, default=1, help="building seed (default 1)")
    add_json_option(sim)
    sim.set_defaults(func=_simulate)


def _add_config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="walkaid YAML config (default: built-in defaults)")
    parser.add_argument("--model", metavar="FILE", help="exported model file (overrides model.path)")


def _config(args: argparse.Namespace):
    from walkaid.config import load_config

    config = load_config(args.config)
    if args.model:
        config.model.path = args.model
    return config


MAX_FRAMES = 1_000_000  # a benchmark of more frames is a mistake, not a measurement
MAX_LIVE_S = 24 * 3600.0  # bench live: a day
MAX_SOAK_MIN = 7 * 24 * 60.0  # bench soak: a week
MIN_SOAK_MIN = 0.2  # bench soak: a shorter run has no room for its stalls to be seen as faults


def _in_range(name: str, value: float, minimum: float, maximum: float | None = None, unit: str = "") -> None:
    """One line unless minimum <= value (<= maximum, when there is one)."""
    if not value >= minimum or (maximum is not None and value > maximum):
        allowed = (f">= {minimum:g}" if maximum is None else f"{minimum:g} to {maximum:,.0f}") + (f" {unit}" if unit else "")
        raise UserError(f"{name} must be {allowed}, got {value if isinstance(value, int) else format(value, 'g')}")


def _model(args: argparse.Namespace) -> int:
    from walkaid.bench.model import bench, format_table

    from walkaid.config import MAX_THREADS

    _in_range("--threads", args.threads, 1, MAX_THREADS)
    _in_range("--frames", args.frames, 1, MAX_FRAMES)
    _in_range("--reference-frames", args.reference_frames, 0, MAX_FRAMES)
    check_json_target(args.json)
    settings = {"model": args.model, "threads": args.threads, "frames": args.frames, "reference_frames": args.reference_frames}
    results = bench(args.model, threads=args.threads, frames=args.frames, reference_frames=args.reference_frames)
    emit(envelope("model", settings, results), format_table(settings, results), args.json)
    return 0


def _live(args: argparse.Namespace) -> int:
    from walkaid.bench.live import format_report, run_bench

    if not 0 < args.seconds <= MAX_LIVE_S:
        raise UserError(f"--seconds must be more than 0 and at most {MAX_LIVE_S:.0f} (a day), got {args.seconds:g}")
    return _run_loop_bench(args, "live", {"seconds": args.seconds}, lambda c: run_bench(c, seconds=args.seconds), format_report)


def _soak(args: argparse.Namespace) -> int:
    from walkaid.bench.soak import format_soak, run_soak

    if not MIN_SOAK_MIN <= args.minutes <= MAX_SOAK_MIN:
        raise UserError(f"--minutes must be at least {MIN_SOAK_MIN:g} (its two sound stalls and the faults they raise need "
                        f"{60 * MIN_SOAK_MIN:.0f} s) and at most {MAX_SOAK_MIN:.0f} (a week), got {args.minutes:g}")
    return _run_loop_bench(args, "soak", {"minutes": args.minutes}, lambda c: run_soak(c, seconds=60 * args.minutes), format_soak)


def _run_loop_bench(args: argparse.Namespace, name: str, settings: dict, measure, format_table) -> int:
    """The live-loop benchmarks: the config (and --model) as ``walkaid run`` reads them, then measure."""
    check_json_target(args.json)
    config = _config(args)
    results = measure(config)
    settings = {**settings, "config": args.config, "model": config.model.path}
    emit(envelope(name, settings, results), format_table(results), args.json)
    return 0


def _preprocess(args: argparse.Namespace) -> int:
    from walkaid.config import FisheyeConfig
    from walkaid.data.fisheye import View, benchmark, frame_layout
    from walkaid.runtime.loop import MIN_FRAME_SIDE_PX

    view = View()
    if args.model is not None:
        from walkaid.modelfile import read_metadata

        given = [f"--{name}" for name in ("size", "layout") if getattr(args, name) is not None]
        if given:
            raise UserError(f"{' and '.join(given)}: --model {args.model} sets {'them' if len(given) > 1 else 'it'}; give one or the other")
        meta = read_metadata(args.model)
        args.size, args.layout = int(meta["image_size"]), frame_layout(int(meta["channels"]))
        view = View.from_meta((meta.get("preprocessing") or {}).get("view"))
    args.size = 128 if args.size is None else args.size
    args.layout = args.layout or "mono"
    for name in ("width", "height"):  # the live loop reads no frame under MIN_FRAME_SIDE_PX; 8K is the largest camera it could meet
        _in_range(f"--{name}", getattr(args, name), MIN_FRAME_SIDE_PX, 8192, "px")
    _in_range("--size", args.size, 1, 8192, "px")
    _in_range("--frames", args.frames, 1, MAX_FRAMES)
    check_json_target(args.json)
    settings = {"width_px": args.width, "height_px": args.height, "size_px": args.size, "lens": args.lens,
                "layout": args.layout, "view": view.describe(), "model": args.model, "frames": args.frames}
    r = benchmark(FisheyeConfig(lens=args.lens), (args.height, args.width), args.size, args.frames, args.layout, view=view)
    table = (f"walkaid bench preprocess: {args.width}x{args.height} -> {args.size}x{args.size} ({args.lens}, {args.layout}, "
             f"{view.describe()}): "
             f"{r['median_ms']:.2f} ms/frame median, {r['p95_ms']:.2f} ms p95 over {args.frames} frames "
             f"(maps built once in {r['setup_ms']:.1f} ms)")
    emit(envelope("preprocess", settings, r), table, args.json)
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from walkaid.data.sim_commands import SIZE_RANGE_PX

    low, high = SIZE_RANGE_PX
    if not low <= args.size <= high or args.size % 2:
        raise UserError(f"--size must be an even number of pixels from {low} to {high}, got {args.size}")
    _in_range("--frames", args.frames, 1, MAX_FRAMES)
    _in_range("--seed", args.seed, 0)
    check_json_target(args.json)
    from walkaid.data.sim.simulate import benchmark

    settings = {"size_px": args.size, "frames": args.frames, "seed": args.seed}
    results, lines = {}, []
    for depth in (False, True):
        r = benchmark(size_px=args.size, frames=args.frames, seed=args.seed, with_depth=depth)
        name = "mono+depth" if depth else "mono"
        results[name] = r
        lines.append(f"walkaid bench simulate: {r['size_px']}x{r['size_px']} {name}: {r['fps_cpu']:.1f} frames/s on one core "
                     f"(CPU time; {r['fps']:.1f} frames/s wall clock), {r['frames']} frames")
    emit(envelope("simulate", settings, results), "\n".join(lines), args.json)
    return 0
