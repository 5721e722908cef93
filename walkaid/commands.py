"""Foundation commands: ``walkaid config {default,check}`` and ``walkaid model info``."""

from __future__ import annotations

import argparse
import json

from walkaid.errors import UserError


def register(subparsers: argparse._SubParsersAction) -> None:
    config = subparsers.add_parser("config", help="print the default config or check a config file")
    config_sub = config.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    default = config_sub.add_parser("default", help="print the default config, every key commented")
    default.set_defaults(func=_config_default)
    check = config_sub.add_parser("check", help="validate a config file (one line per problem, exit 2 if any)")
    check.add_argument("file", help="YAML config file, or - for standard input")
    check.set_defaults(func=_config_check)

    model = subparsers.add_parser("model", help="facts about the networks")
    model_sub = model.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    info = model_sub.add_parser(
        "info",
        help="parameters and multiply-adds per frame, counted on the real module",
        description="Builds the network and counts its parameters, and its multiply-adds for one "
        "frame with torch.utils.flop_counter (a multiply-add = 2 FLOPs).",
    )
    info.add_argument("file", nargs="?", metavar="FILE",
                      help="a model file (walkaid export or adapt, e.g. models/gonet-t.fp32.pt): its network is counted, "
                      "and what the file records is printed (input and view, precision, thresholds, the data it was "
                      "trained on, what it was adapted on); without it, the network the options below describe "
                      "(the defaults are the paper's)")
    for flag, default, words in (("--arch", "gonet-t", "network (default gonet-t)"),
                                 ("--features", "R+D+F", "feature set: R, D, F, R+D, D+F, R+F or R+D+F (default R+D+F)"),
                                 ("--size", 128, "image size in pixels, a multiple of 16 from 32 to 512 (default 128)"),
                                 ("--width", 64, "base width w of the conv stacks, 1 to 256 (default 64)"),
                                 ("--channels", 3, "input channels: 3 mono, 6 stereo, 4 RGB-D (default 3)"),
                                 ("--latent", 100, "latent size z (default 100)")):
        kind = {"type": int} if isinstance(default, int) else {"choices": ("gonet", "gonet-t")} if flag == "--arch" else {}
        info.add_argument(flag, default=None, help=words, **kind)
    info.set_defaults(network_defaults={"arch": "gonet-t", "features": "R+D+F", "size": 128, "width": 64, "channels": 3,
                                        "latent": 100})
    info.add_argument("--json", action="store_true", help="print JSON (keys include params and macs)")
    info.set_defaults(func=_model_info)


def _config_default(args: argparse.Namespace) -> int:
    from walkaid.config import default_config_text

    print(default_config_text(), end="")
    return 0


def _config_check(args: argparse.Namespace) -> int:
    import os
    import sys
    from pathlib import Path

    from walkaid.config import ConfigError, check_config
    from walkaid.configbase import Problem
    from walkaid.modelfile import read_metadata
    from walkaid.outdir import check_writable_dir
    from walkaid.resources import SHIPPED_FOLDERS, override_note
    from walkaid.runtime.events import event_log_path, event_log_problem
    from walkaid.runtime.model import resolve_model_path
    from walkaid.runtime.sounds import check_sounds_dir

    try:
        checked = check_config(args.file)  # not a file, or not YAML: a ConfigError, nothing more to check
        # what `walkaid run` would refuse besides: checked on each key that is valid, whatever else is wrong
        sounds = checked.valid.get(("audio", "sounds_dir"))
        if sounds is not None and os.path.isdir(sounds):  # not a folder: a problem already
            try:
                check_sounds_dir(sounds, checked.valid.get(("audio", "sample_rate_hz"), 44100))  # as they will play
            except UserError as exc:  # "audio.sounds_dir '...': what is wrong with its files"
                checked.add_problems([Problem(checked.line(("audio", "sounds_dir")), str(exc))])
        model = checked.valid.get(("model", "path"))
        if model is not None and not resolve_model_path(model).is_file():  # `walkaid run` would refuse it: say so now
            places = []  # where a relative path was looked for (config.beside_config, resources.find_shipped_file)
            if not os.path.isabs(model):
                if str(args.file) != "-":
                    places.append(f"beside {args.file}")
                places.append(f"in {os.getcwd()}")
                if Path(model).parts[0] in SHIPPED_FOLDERS:
                    places.append("among the shipped models" + override_note(model))
            looked = f" (looked for {', '.join(places[:-1])} and {places[-1]})" if len(places) > 1 else ""
            what = "a folder, not a model file" if resolve_model_path(model).is_dir() else f"no such model file{looked}"
            checked.add_problems([Problem(checked.line(("model", "path")), f"model.path {model}: {what} (make one "
                                          "with `walkaid export` or `walkaid adapt`, or name a shipped one such as "
                                          "models/gonet-t.fp32.pt)")])
        elif model is not None:
            try:
                read_metadata(resolve_model_path(model))  # the file's own metadata: a checkpoint or text file is refused
            except UserError as exc:
                checked.add_problems([Problem(checked.line(("model", "path")), f"model.path {exc}")])
        if checked.valid.get(("audio", "backend")) == "none":
            from walkaid.runtime.live import NONE_BACKEND_REFUSED

            checked.add_problems([Problem(checked.line(("audio", "backend")), NONE_BACKEND_REFUSED)])
        event_log = checked.valid.get(("logging", "event_log"))  # None: not in the file, or off
        recording = checked.valid.get(("audio", "recording_path"))  # written by the recording backend only
        recording = recording if checked.valid.get(("audio", "backend")) == "recording" else None
        for key, path in ((("logging", "event_log"), event_log and event_log_path(event_log)),
                          (("audio", "recording_path"), recording and Path(recording))):
            if not path:
                continue
            try:  # a file `walkaid run` makes: its folder must take new files
                check_writable_dir(path.parent, flag=".".join(key))
                if key[0] == "audio" and path.exists():
                    raise UserError(f"audio.recording_path {path}: already exists (a recording is never overwritten)")
                if key[0] == "logging" and (problem := event_log_problem(path)):
                    raise UserError(f"logging.event_log {path}: {problem}")
            except UserError as exc:
                checked.add_problems([Problem(checked.line(key), str(exc))])
        cfg = checked.raise_if_any()
    except ConfigError as exc:
        for problem in exc.problems:
            print(f"walkaid: config error: {problem}", file=sys.stderr)
        for note in exc.notes:
            print(f"walkaid: note: {note}", file=sys.stderr)
        return 2
    name = "<stdin>" if args.file == "-" else args.file
    h = cfg.hysteresis.resolved()
    print(
        f"{name}: OK (sensitivity {cfg.hysteresis.sensitivity}: t_enter {h['t_enter']}, t_exit {h['t_exit']}, "
        f"dwell_enter_s {h['dwell_enter_s']}, dwell_exit_s {h['dwell_exit_s']}; model {cfg.model.path})"
    )
    return 0


def _model_info(args: argparse.Namespace) -> int:
    from walkaid.nets.info import count_model

    from walkaid.train.config import check_network_size

    given = [f"--{name}" for name in args.network_defaults if getattr(args, name) is not None]
    about_file: list[str] = []
    if args.file is not None:
        if given:
            raise UserError(f"{args.file}: a model file's network is its own, so {', '.join(given)} cannot be given with "
                            "it (the options describe a network without a file)")
        about_file = _model_file_lines(args.file, args)
    for name, default in args.network_defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, default)
    check_network_size(args.size, args.width, args.latent)
    if args.channels not in (3, 4, 6):
        raise UserError(f"--channels must be 3 (mono), 4 (RGB-D) or 6 (stereo), got {args.channels}")
    try:
        info = count_model(args.arch, features=args.features, image_size=args.size, width=args.width,
                           channels=args.channels, latent=args.latent)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        print(json.dumps({**info, "file": args.metadata} if args.file else info, indent=2))
        return 0
    if about_file:
        print("\n".join(about_file))
    print(f"{info['arch']} ({info['features']}) at {args.size} px, {args.channels} channels, width {args.width}, latent {args.latent}")
    print(f"  parameters        {info['params']:>15,}  ({info['params'] / 1e6:.2f} M)")
    print(f"  multiply-adds     {info['macs']:>15,}  ({info['macs'] / 1e9:.3f} G per frame)")
    for name, part in info["parts"].items():
        print(f"    {name:<14}{part['params']:>15,} params {part['macs']:>15,} MACs")
    return 0


def _model_file_lines(path: str, args: argparse.Namespace) -> list[str]:
    """What a model file records, in a few lines; sets ``args``' network options (and ``args.metadata``) from it."""
    from walkaid.data.fisheye import View
    from walkaid.modelfile import read_metadata
    from walkaid.runtime.model import resolve_model_path

    resolved = resolve_model_path(path)
    if resolved.is_dir():
        raise UserError(f"{path}: a folder, not a model file (walkaid export or adapt writes NAME.pt)")
    meta = read_metadata(resolved)  # not a model file: one line naming it
    net = meta.get("config") or {}
    args.metadata = meta
    args.arch, args.features, args.size = meta.get("arch", "gonet-t"), meta.get("features", "R+D+F"), int(meta["image_size"])
    args.width, args.channels, args.latent = int(net.get("width", 64)), int(meta["channels"]), int(net.get("latent", 100))
    pre = meta.get("preprocessing") or {}
    view = pre.get("view")  # None: the whole lens
    thresholds = meta.get("thresholds") or {}
    quantization = meta.get("quantization") or {}
    lines = [f"{resolved}: {meta.get('precision', '?')}"
             + (f" ({quantization.get('activation_bits')}-bit activations, {meta.get('quantized_engine')} engine)"
                if quantization else ""),
             f"  input         {args.size} x {args.size} px, {meta.get('layout', 'mono')}, "
             + View.from_meta(view).describe(),
             f"  thresholds    t_enter {thresholds.get('t_enter')}, t_exit {thresholds.get('t_exit')} "
             f"({thresholds.get('source', 'recorded')})",
             f"  trained on    data {str(meta.get('data_fingerprint'))[:12]} (weights {str(meta.get('weights_sha256'))[:12]})"]
    adapted = meta.get("adapted")
    if adapted:
        walks = ", ".join(adapted.get("walks", []))
        lines.append(f"  adapted on    {walks}: {adapted.get('train_frames')} frames learnt, {adapted.get('held_out_frames')} "
                     f"held out, logit offset {adapted.get('logit_offset'):+g}, from {adapted.get('from_checkpoint')}")
    if meta.get("untrained"):
        lines.append("  UNTRAINED: its warnings mean nothing, never walk with it")
    return lines
