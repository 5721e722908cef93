"""CLI: ``walkaid export`` and ``walkaid export-study`` (heavy imports inside the handlers)."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from walkaid.errors import finite_float
from walkaid.resources import shipped_or_given

log = logging.getLogger(__name__)


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (argparse turns the ValueError into one usage line, exit 2)."""
    value = int(text)
    if value < 1:
        raise ValueError(text)
    return value


_positive_int.__name__ = "positive integer"  # what argparse names in "invalid positive integer value: '0'"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "export",
        help="write the TorchScript model the aid runs (int8 by default), verified against the float model",
        description="Export a trained GONet+T (a run directory holding gonet-t.ckpt, or a checkpoint file) "
        "as a TorchScript file with the one-frame step API. The int8 copy is calibrated on positive "
        "training frames and verified on held-out frames; if it disagrees with the float model "
        "(max |dp| or decisions at 0.5), nothing is written.",
    )
    p.add_argument("source", nargs="?", metavar="RUN_OR_CHECKPOINT", type=shipped_or_given, help="run directory or GONet+T checkpoint")
    p.add_argument("--out", required=True, metavar="FILE", help="model file to write, e.g. models/gonet-t.int8.pt")
    p.add_argument("--force", action="store_true", help="replace --out if it is already there (never the checkpoint exported)")
    precision = p.add_mutually_exclusive_group()
    precision.add_argument("--int8", dest="precision", action="store_const", const="int8", help="int8 (default)")
    precision.add_argument("--fp32", dest="precision", action="store_const", const="fp32", help="float32, no quantization")
    p.add_argument("--calibration", metavar="DATA", help="dataset directory: train positives calibrate, val/test frames verify "
                   "(without it: frames from the model's own generator, with a warning)")  # fmt: skip
    p.add_argument("--verify-frames", type=_positive_int, default=200, metavar="N",
                   help="held-out frames (val, else test, in walk order) the export is verified on (default 200)")  # fmt: skip
    p.add_argument("--engine", default="x86", help="quantized engine (default x86; see torch.backends.quantized.supported_engines)")
    p.add_argument("--max-dp", type=finite_float, default=None, metavar="P", help="largest allowed |dp| against the float model (default 0.02)")
    p.add_argument("--max-flips", type=finite_float, default=None, metavar="FRACTION",
                   help="largest allowed fraction of frames whose decision at 0.5 differs (default 0.01)")  # fmt: skip
    untrained = p.add_argument_group("untrained model, for plumbing tests only (p means nothing)")
    untrained.add_argument("--untrained", action="store_true", help="export a random-init GONet+T instead of a checkpoint")
    untrained.add_argument("--size", type=int, help="image size in px, a multiple of 16 (with --untrained; default 32)")
    untrained.add_argument("--width", type=int, help="GAN width w (with --untrained; default 8, the paper's 64)")
    untrained.add_argument("--channels", type=int, help="3 mono, 6 stereo, 4 RGB-D (with --untrained; default 3)")
    untrained.add_argument("--seed", type=int, help="random seed (with --untrained; default 0)")
    p.set_defaults(func=_export, precision="int8")

    st = subparsers.add_parser(
        "export-study",
        help="how well int8 can agree with a trained model: each int8 recipe, and the float model under pixel noise",
        description="Score the int8 recipes (7- or 8-bit activations, with and without bias correction) against the "
        "float model on the held-out frames export verifies on, and the float model's own sensitivity to "
        "Gaussian pixel noise. Writes nothing.",
    )
    st.add_argument("source", metavar="RUN_OR_CHECKPOINT", type=shipped_or_given, help="run directory or GONet+T checkpoint")
    st.add_argument("--calibration", required=True, metavar="DATA", help="dataset directory (as for export)")
    st.add_argument("--verify-frames", type=_positive_int, default=200, metavar="N", help="held-out frames scored (default 200)")
    st.add_argument("--noise", type=finite_float, nargs="*", default=[1.0, 2.0], metavar="GREY",
                    help="noise levels, sigma in grey levels of 255 (default 1 2)")  # fmt: skip
    st.add_argument("--engine", default="x86", help="quantized engine (default x86)")
    st.add_argument("--json", action="store_true", help="print JSON instead of tables")
    st.set_defaults(func=_study)


UNTRAINED_DEFAULTS = {"size": 32, "width": 8, "channels": 3, "seed": 0}  # --untrained's network, when not given


def check_out(out: Path, source: str | None, *, force: bool) -> None:
    """Refuse an --out that would overwrite a file without --force, or, ever, the checkpoint being exported."""
    from walkaid.errors import UserError

    from walkaid.outdir import require_new_file

    if out.is_dir():
        raise UserError(f"--out {out}: a folder; give the model file to write, e.g. {out / 'gonet-t.fp32.pt'}")
    if source and (out.exists() or out.is_symlink()) and out.resolve() in {
            Path(source).resolve(), (Path(source) / "gonet-t.ckpt").resolve()}:
        raise UserError(f"--out {out}: that is the checkpoint being exported; give the model file a new name")
    if out.suffix != ".pt":  # run, replay and adapt take NAME.pt
        raise UserError(f"--out {out}: a model file is named NAME.pt, e.g. gonet-t.fp32.pt")
    require_new_file(out, force=force)  # and its folder can be written: now, not after quantizing


def _export(args: argparse.Namespace) -> int:
    from walkaid.errors import UserError

    for flag, value in (("--max-dp", args.max_dp), ("--max-flips", args.max_flips)):
        if value is not None and not 0 <= value <= 1:
            raise UserError(f"{flag} must be between 0 and 1, got {value:g}")
    check_out(Path(args.out), args.source, force=args.force)
    if args.precision == "int8":
        from walkaid.export.quantize import check_engine

        check_engine(args.engine)
    limits = {k: v for k, v in (("max_abs_dp", args.max_dp), ("max_flip_fraction", args.max_flips)) if v is not None}
    given = [f"--{name}" for name in UNTRAINED_DEFAULTS if getattr(args, name) is not None]
    if given and not args.untrained:  # a trained model's size, width, channels and seed are its checkpoint's
        raise UserError(f"{', '.join(given)}: only with --untrained (a checkpoint exports at its own size, width and channels)")
    for name, default in UNTRAINED_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, default)
    if args.seed < 0:
        raise UserError(f"--seed must be 0 or more, got {args.seed}")
    if args.untrained:
        from walkaid.train.config import check_network_size

        check_network_size(args.size, args.width)
        if args.channels not in (3, 4, 6):
            raise UserError(f"--channels must be 3 (mono), 4 (RGB-D) or 6 (stereo), got {args.channels}")
        if args.source or args.calibration:
            raise UserError("--untrained exports a random model: give no RUN_OR_CHECKPOINT and no --calibration")
        from walkaid.export.frames import generated_frames
        from walkaid.export.script import export_model
        from walkaid.export.untrained import untrained_nets

        try:
            nets = untrained_nets(args.size, args.width, args.channels, seed=args.seed)
        except ValueError as exc:
            raise UserError(f"--untrained: {exc}") from None
        log.warning("exporting an UNTRAINED model: for plumbing tests only, its p means nothing")
        from walkaid.config import SENSITIVITY_PRESETS

        standard = SENSITIVITY_PRESETS["standard"]
        meta = {"untrained": True,
                "thresholds": {"t_enter": standard["t_enter"], "t_exit": standard["t_exit"], "source": "standard preset"}}
        written = export_model(nets, args.out, generated_frames(nets["gen"], verification=args.verify_frames), precision=args.precision,
                               engine=args.engine, meta=meta, **limits)  # fmt: skip
    else:
        if not args.source:
            raise UserError("export needs RUN_OR_CHECKPOINT (or --untrained for a plumbing-test model)")
        from walkaid.export.script import export_checkpoint

        written = export_checkpoint(args.source, args.out, precision=args.precision, calibration=args.calibration,
                                    verify_frames=args.verify_frames, engine=args.engine, **limits)  # fmt: skip
    v = written["verification"]
    print(f"wrote {args.out}: {written['precision']} GONet+T {written['image_size']} px, max |dp| {v['max_abs_dp']:.4f}, "
          f"p99 {v['p99_abs_dp']:.4f}, decision flips {v['decision_flips']}/{v['frames']} ({v['source']})")  # fmt: skip
    print(one_way_note(v))
    return 0


def one_way_note(v: dict) -> str:
    """What the float model itself called the verification frames: the agreement above means little when it
    calls them all one way (found by a helper: an untrained-looking tiny model passed with no flip to make)."""
    share, (low, high) = v.get("called_traversable_fraction"), v.get("p_range") or (None, None)
    if share is None or low is None:
        return "the float model's own calls on these frames were not recorded"
    line = f"the float model calls {100 * share:.0f}% of these frames traversable (p {low:.3f} to {high:.3f})"
    return line + ("; all one way, so the agreement says little" if share in (0.0, 1.0) else "")


def _study(args: argparse.Namespace) -> int:
    from walkaid.errors import UserError
    from walkaid.export.frames import dataset_frames
    from walkaid.export.quantize import check_engine
    from walkaid.export.script import load_gonet_t, trained_view
    from walkaid.export.study import format_markdown, no_eight_bit_note, noise_rows, recipe_rows
    from walkaid.export.verify import reference_outputs

    if any(not (0 < g <= 64) for g in args.noise):
        raise UserError(f"--noise levels must be in (0, 64] grey levels, got {' '.join(f'{g:g}' for g in args.noise)}")
    check_engine(args.engine)
    if not args.noise:
        raise UserError("--noise needs one or more levels in grey levels, e.g. --noise 1 2 4")
    payload, nets = load_gonet_t(args.source)
    cfg = nets["temporal"].cfg
    frames = dataset_frames(args.calibration, cfg.image_size, cfg.channels, verification=args.verify_frames)
    trained_view(payload, frames)  # the study's frames must be the ones the model sees (another view is refused)
    reference = reference_outputs(nets, frames.verification)  # the float model on the clean frames, once
    recipe, noise = recipe_rows(nets, frames, reference, args.engine), noise_rows(nets, frames, reference, args.noise)
    print(json.dumps({"frames": frames.source, "recipes": recipe, "noise": noise, "note": no_eight_bit_note(recipe)}, indent=1)
          if args.json
          else format_markdown(recipe, noise, frames.source))  # fmt: skip
    return 0

