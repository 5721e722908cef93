"""CLI: ``walkaid adapt`` (heavy imports inside the handler)."""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from walkaid.errors import finite_float
from walkaid.resources import shipped_or_given

log = logging.getLogger(__name__)

HELP = """\
Adapt the model to the place where the aid will be worn, from one guided walk. WALK is a recorded
walk (`walkaid run --record`), a video or an image folder from that place, taken as the live loop
takes it (a frame per tick at rate.inference_hz: a 30 fps video gives 3 a second). Its frames are
taken as traversable, except the time ranges given with --exclude (anything that was in the way),
what a walk's hazards.csv says was in the way (its spans, as `walkaid replay` scores them: from a
moment before each start until clear walking resumes after its end), and, where the walk has speed
telemetry, the frames the speed rule does not certify (and frames the live loop would not read: no
picture, or too small). InvGen and the generator are fine-tuned on them (positives only, as the
paper trains the GAN; the discriminator and the heads are not fine-tuned); the walk from where its
last quarter of usable frames begins is held out. Before it, the excluded ranges (read as
"something was in the way") and the clear walking recalibrate the output (logit x a + b; one walk,
at least 30 frames of each, and an output that already tells them apart); then the output is
shifted by the smallest amount under which the held-out part, with the standard preset, raises at
most --max-false-alarms (counted as `walkaid evaluate warnings` counts them, through the same live
loop over the recorded p: each unbroken spell of UNSAFE during clear walking; clear walking resumes
2 s after an excluded range) and spends at most 5% of its clear walking UNSAFE, but never so far
that an excluded range the model warned of goes unwarned (one walk): then the target is missed and
said so. Every excluded range is then compared with the model it started from: a WARNING line names
each one the adapted model no longer warns of, or warns of more than 1 s later. The new file is
exported and verified like `walkaid export` and records what it was adapted on; its checkpoint is
written beside it (NAME.ckpt). Ctrl-C stops cleanly: the same command again resumes."""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("adapt", help="adapt the model to the wearer's own building from one guided walk",
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("walks", nargs="+", metavar="WALK", help="recorded walk folders, videos or image folders")
    p.add_argument("--model", required=True, metavar="MODEL", type=shipped_or_given,
                   help="a GONet+T checkpoint or training run, or an exported model file with its checkpoint beside it "
                        "(models/gonet-t.fp32.pt -> models/gonet-t.ckpt)")  # fmt: skip
    p.add_argument("--out", required=True, metavar="FILE", help="the adapted model file to write (new), e.g. home.fp32.pt")
    p.add_argument("--exclude", action="append", default=[], metavar="START-END",
                   help="seconds of the walk to leave out (something was in the way), e.g. 12.5-14.0; repeatable; "
                        "they are also what the output is calibrated to warn of, so mark what was in the way, not "
                        "more; with several walks, they apply to every walk (and the output is not calibrated)")  # fmt: skip
    p.add_argument("--steps", type=int, default=400, help="fine-tuning steps (default 400: 2 to 3 min of fine-tuning on one CPU core at 64 px, "
                   "as `walkaid evaluate adapt` measured it)")
    p.add_argument("--max-false-alarms", type=finite_float, default=1.0, metavar="PER_10MIN",
                   help="false alarms allowed per 10 minutes on the held-out part (default 1)")  # fmt: skip
    p.add_argument("--int8", action="store_true", help="export int8 (default float32, as the shipped default)")
    p.add_argument("--calibration-frames", type=int, default=128, help=argparse.SUPPRESS)
    p.add_argument("--config", metavar="FILE", help="walkaid config whose fisheye section reads the walks' frames")
    p.add_argument("--fps", type=finite_float, metavar="HZ", help="frame rate of image folders (default 3) or videos (default: "
                   "their own stamps), as `walkaid replay --fps`: --exclude's seconds count in it")
    p.add_argument("--seed", type=int, default=0, help="seed of the batch order and augmentation (default 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_adapt)


def checkpoint_beside(model_file: Path) -> Path:
    """models/gonet-t.fp32.pt -> models/gonet-t.ckpt (the checkpoint an exported file was made from)."""
    name = model_file.name
    for suffix in (".fp32.pt", ".int8.pt", ".pt"):
        if name.endswith(suffix):
            return model_file.with_name(name[: -len(suffix)] + ".ckpt")
    return model_file.with_suffix(".ckpt")


def _source(model: str) -> tuple[Path, dict | None]:
    """The checkpoint to fine-tune, and the model file's metadata (None: a checkpoint or run was given)."""
    from walkaid.errors import UserError
    from walkaid.export.script import resolve_checkpoint
    from walkaid.modelfile import read_metadata
    from walkaid.resources import find_shipped_file

    path = find_shipped_file(model)
    if not path.exists():
        raise UserError(f"--model {model}: no such model file, checkpoint or training run")
    if path.is_dir() or path.suffix == ".ckpt":
        return resolve_checkpoint(path), None
    if path.suffix != ".pt":
        raise UserError(f"--model {model}: not a model (a walkaid model file NAME.pt with NAME.ckpt beside it, "
                        "a checkpoint .ckpt or a training run folder)")
    beside = checkpoint_beside(path)
    if not beside.is_file():
        raise UserError(f"--model {model}: an exported file cannot be fine-tuned and its checkpoint {beside} is missing "
                        "(give the training run or its gonet-t.ckpt)")
    return beside, read_metadata(path)


def _check_checkpoint_matches(model: str, checkpoint: Path, metadata: dict | None, payload: dict, nets: dict) -> None:
    """Refuse a model file whose checkpoint beside it is another model's (found by a caregiver's walk-through:
    models/gonet-t.int8.pt is the previous model, its gonet-t.ckpt the current one, and adapting "it" gave a
    model that is always UNSAFE). The file records the sha256 of the float weights it was exported from."""
    from walkaid.errors import UserError
    from walkaid.export.script import weights_sha256

    recorded = (metadata or {}).get("weights_sha256")
    if not recorded or recorded == weights_sha256(nets):
        return
    file_data, checkpoint_data = (metadata or {}).get("data_fingerprint"), payload.get("data_fingerprint")
    trained = (f", trained on other data ({checkpoint_data[:12]}, the file's {file_data[:12]})"
               if file_data and checkpoint_data and file_data != checkpoint_data else "")
    raise UserError(f"--model {model}: the checkpoint beside it, {checkpoint}, holds other weights than the file was "
                    f"exported from{trained}, so it cannot be adapted from; give the model file that was exported from "
                    "that checkpoint (models/gonet-t.fp32.pt for the shipped one)")


def check_adaptable(model: str) -> tuple[Path, dict | None, dict, dict]:
    """What adapt fine-tunes ``model`` from: (checkpoint, the model file's metadata, its payload, nets); a model it
    cannot fine-tune (an exported file without its checkpoint beside it, or with another model's) is refused in
    one line. ``walkaid evaluate adapt`` asks before minutes of simulation."""
    from walkaid.export.script import load_gonet_t

    source, metadata = _source(model)
    payload, nets = load_gonet_t(source)
    _check_checkpoint_matches(model, source, metadata, payload, nets)
    return source, metadata, payload, nets


def _adapt(args: argparse.Namespace) -> int:
    from walkaid.errors import UserError
    from walkaid.train import adapt

    if args.steps < 1:
        raise UserError(f"--steps must be at least 1, got {args.steps}")
    if args.calibration_frames < 1:
        raise UserError(f"--calibration-frames must be at least 1 (int8 calibration frames), got {args.calibration_frames}")
    if not 0 <= args.max_false_alarms < float("inf"):
        raise UserError(f"--max-false-alarms must be a number of 0 or more per 10 minutes, got {args.max_false_alarms}")
    if args.seed < 0:
        raise UserError(f"--seed must be 0 or more, got {args.seed}")
    excludes = [adapt.parse_time_range(text) for text in args.exclude]
    settings = adapt.AdaptSettings(steps=args.steps, max_false_alarms_per_10min=args.max_false_alarms, seed=args.seed)
    summary = adapt_model(args.walks, args.model, Path(args.out), excludes=excludes, settings=settings,
                          config_path=args.config, int8=args.int8, calibration_frames=args.calibration_frames,
                          progress=not args.no_progress, fps=args.fps)
    for line in summary_lines(summary, settings, Path(args.out)):
        print(line)
    return 0


def summary_lines(summary: dict, settings, out: Path) -> list[str]:
    """What `walkaid adapt` prints when it has written ``out``: what it learnt from, the held-out part before and
    after beside the floors, the caregiver's ranges, the targets missed, the file."""
    lines: list[str] = []
    info = summary["fine_tune"]
    after_fa = next(r for r in summary["offset_sweep"] if r["logit_offset"] == summary["logit_offset"])
    by_spans = summary["excluded_by_spans_frames"]
    whose = "walks'" if len(summary["walks"]) > 1 else "walk's"
    unjudged = summary.get("unjudged_frames", 0)
    uncertified = summary["excluded_frames"] - summary["excluded_by_caregiver_frames"] - unjudged
    train, held = summary["train_frames"], summary["held_out_frames"]
    from_cut = summary.get("from_cut_frames", held)  # the held-out part, and the unread frames within it
    unread_held = f" ({from_cut - held} of them the live loop would not read)" if from_cut > held else ""
    lines.append(f"adapted on {train} frames of {len(summary['walks'])} walk(s), {info['steps']} steps in {info['elapsed_s']:.0f} s"
                 + (f" (resumed at step {info['resumed_at_step']})" if info.get("resumed_at_step") else "") + ". "
                 f"Of the {summary['frames']} frames, {train} were learnt from, {summary['frames'] - train - from_cut} before "
                 f"the held-out part left out and the last {from_cut} held out{unread_held}; {summary['excluded_frames']} "
                 "were left out in all "
                 f"({summary['excluded_by_caregiver_frames'] - by_spans} by --exclude, "
                 + (f"{by_spans} by the {whose} {' and '.join(summary['spans_files'])}, " if summary["spans_files"] else "")
                 + (f"{unjudged} that the live loop would not read: no picture, or too small to read, "
                    if unjudged else "")
                 + f"{uncertified} not certified by the speed rule)")
    c = summary["output_calibration"]
    lines.append(f"output not calibrated: {c['skipped']}" if "skipped" in c else
                 f"output calibrated on {c['excluded_frames']} excluded and {c['clear_frames']} clear frames before the "
                 f"held-out part: logit x {c['scale']:.2f} {c['shift']:+.2f} (the output ranked clear walking above the excluded "
                 f"stretches with AUC {c['auc']:.2f}; a constant ranks at 0.5, the caregiver's word at 1)")
    before_fa = summary["held_out_false_alarms_before"]
    mean_p = f"mean p {summary['held_out_mean_p_before']:.3f} -> {summary['held_out_mean_p_after']:.3f}"
    if math.isnan(before_fa["per_10min"]):  # said below, with what to do; no rate and no floors to print
        lines.append(f"held-out part ({summary['held_out_frames']} frames): no clear walking to count false alarms in; {mean_p}")
    else:
        lines.append(f"held-out part ({summary['held_out_frames']} frames, its clear walking scored, the standard preset): "
                     f"false alarms per 10 min {before_fa['per_10min']:.2f} before, {after_fa['per_10min']:.2f} after "
                     f"(logit offset {summary['logit_offset']:+.2f}, chosen on this part: check on another walk with "
                     "`walkaid replay`); clear walking UNSAFE "
                     f"{before_fa['clear_unsafe_fraction']:.1%} before, {after_fa['clear_unsafe_fraction']:.1%} after; {mean_p}")
        always, never, word = (summary["held_out_references"][k] for k in ("always_unsafe", "never_unsafe", "caregiver"))
        lines.append(f"  beside it, under the same count: always UNSAFE {always['per_10min']:.2f} and {always['clear_unsafe_fraction']:.1%}, "
                     f"never UNSAFE {never['per_10min']:.2f} and {never['clear_unsafe_fraction']:.1%}, the caregiver's word "
                     f"{word['per_10min']:.2f} and {word['clear_unsafe_fraction']:.1%}")
    k = summary["caregiver_warnings"]
    if k.get("stretches"):
        capped = k["max_offset"] is not None and k["offset_for_target"] > summary["logit_offset"]
        kept = ", and still does after it" if k["warned"] else ""
        lines.append(f"the fine-tuned model warns of {k['warned']} of the {whose} {_count(k['stretches'], 'excluded range')} "
                     f"before the shift (always UNSAFE and the caregiver's word: {k['stretches']}, never UNSAFE: 0)"
                     + (f"; the targets needed logit offset {k['offset_for_target']:+.2f}, which would silence some of them: "
                        f"kept at {summary['logit_offset']:+.2f}" if capped else kept))
    lines += warnings_lines(summary["warnings_against_original"], whose, calibrated="skipped" not in c)
    worse = noisier_than_before(summary["held_out_false_alarms_before"], after_fa)
    if worse:
        lines.append(f"WARNING: on the held-out part the adapted model is noisier than the one it started from ({'; '.join(worse)}): "
                     "keep the model you had, or adapt again on a longer guided walk")
    missed = missed_targets(after_fa, settings)
    if math.isnan(after_fa["per_10min"]):  # held out, but none of it clear walking the count takes (2 s past a range)
        lines.append("the held-out part holds no clear walking to count false alarms in, so the output was not shifted: "
                     "check the model on another walk, or adapt again on a longer one with more of it clear")
    elif missed:
        lines.append(f"the held-out part misses the target{'s' if len(missed) > 1 else ''}: {'; '.join(missed)} "
                     "(a longer guided walk, more --exclude of what was in the way, or a quieter hysteresis may help)")
    v = summary["verification"]
    lines.append(f"wrote {out} ({summary['precision']}, max |dp| {v['max_abs_dp']:.4f} against the float model) and {checkpoint_beside(out)}")
    return lines


def warnings_lines(w: dict, whose: str = "walk's", calibrated: bool = True) -> list[str]:
    """What adapting did to the warnings of the caregiver's excluded ranges, beside the model it started from;
    a loud line for each range it no longer warns of, or warns of later (a late warning is one the wearer
    cannot act on)."""
    if not w["stretches"]:
        return [f"not compared with the model it started from: {w['skipped']}"] if "skipped" in w else []
    lines = [f"beside the model it started from, on the {whose} {_count(w['stretches'], 'excluded range')}: warned of "
             f"{w['warned_before']} before adapting, {w['warned_after']} after"]
    for x in w["lost"]:
        a, b = x["stretch_s"]
        lines.append(f"WARNING: the adapted model no longer warns of the range {a:.1f}-{b:.1f} s{_of(x)} (before: UNSAFE at "
                     f"{x['warned_at_s']:.1f} s)")
    for x in w["later"]:
        a, b = x["stretch_s"]
        lines.append(f"WARNING: the adapted model warns of the range {a:.1f}-{b:.1f} s{_of(x)} {x['now_at_s'] - x['warned_at_s']:.1f} s "
                     f"later (UNSAFE at {x['now_at_s']:.1f} s, before at {x['warned_at_s']:.1f} s)")
    causes = {x.get("by") for x in w["lost"] + w["later"]}
    if causes:
        helps = {"fine-tuning": "fewer --steps or a longer guided walk may help",
                 "output": "where the fine-tuned model alone warned in time, the output's calibration on the excluded "
                           "ranges and its shift did it (mark each range from when the thing came into view until it "
                           "was passed: one marked short teaches a late warning)" if calibrated else
                           "where the fine-tuned model alone warned in time, the output's shift for the false-alarm "
                           "target did it (a higher --max-false-alarms shifts it less)"}
        advice = "; ".join(helps[c] for c in ("fine-tuning", "output") if c in causes) or helps["fine-tuning"]
        lines.append("  check the adapted model on another walk (walkaid replay WALK --model FILE) before the wearer "
                     f"relies on it; {advice}; or keep the model you had")
    return lines


def _of(stretch: dict) -> str:
    """" of WALK" for a stretch of one of several walks."""
    return f" of {stretch['walk']}" if "walk" in stretch else ""


def _count(n: int, thing: str) -> str:
    return f"{n} {thing}" + ("" if n == 1 else "s")


def noisier_than_before(before: dict, after: dict) -> list[str]:
    """Where the adapted model is noisier on the held-out part than the model it started from ([] = nowhere)."""
    worse = []
    if after["per_10min"] > before["per_10min"]:
        worse.append(f"{after['per_10min']:.2f} false alarms per 10 min against {before['per_10min']:.2f}")
    if after["clear_unsafe_fraction"] > before["clear_unsafe_fraction"]:
        worse.append(f"clear walking UNSAFE {after['clear_unsafe_fraction']:.1%} against {before['clear_unsafe_fraction']:.1%}")
    return worse


def missed_targets(held_out: dict, settings) -> list[str]:
    """What the adapted model misses on the held-out part, each with its figure and its limit ([] = none)."""
    missed = []
    if not held_out["per_10min"] <= settings.max_false_alarms_per_10min:
        missed.append(f"{held_out['per_10min']:.2f} false alarms per 10 min of clear walking, at most "
                      f"{settings.max_false_alarms_per_10min:g} wanted")
    if not held_out["clear_unsafe_fraction"] <= settings.max_clear_unsafe_fraction:
        missed.append(f"{held_out['clear_unsafe_fraction']:.1%} of clear walking UNSAFE, at most "
                      f"{settings.max_clear_unsafe_fraction:.0%} wanted")
    return missed


@dataclass
class _WalkFrames:
    """The adaptation walks as the live loop takes them: per walk its frames (uint8), their times,
    which are positives (``keep``) and which the caregiver calls clear walking."""

    images: list = field(default_factory=list)
    times: list = field(default_factory=list)
    keep: list = field(default_factory=list)
    clear: list = field(default_factory=list)
    judged: list = field(default_factory=list)  # per walk, bool per frame: would the live loop read it?
    names: list[str] = field(default_factory=list)
    excluded: int = 0  # frames left out by --exclude or the walk's spans
    unjudged: int = 0  # frames left out besides: the live loop would hold them (no picture, or too small to read)
    by_spans: int = 0  # of which by hazards.csv / truth.csv
    spans_names: list[str] = field(default_factory=list)


def _read_walks(walks: list[str], config, cfg, view, excludes: list[tuple[float, float]],
                use_simulator_truth: bool, fps: float | None = None) -> _WalkFrames:
    """Every walk's frames, one per tick at ``rate.inference_hz``, and which of them adapt may learn from
    (``fps``: the frame rate of image folders and videos, as ``open_input`` takes it)."""
    import numpy as np

    from walkaid.data.annotate import speed_rule
    from walkaid.data.fisheye import SURROUND_FRAMES, Preprocessor, frame_layout, lens_rect, model_lenses
    from walkaid.data.view_check import look, verdict
    from walkaid.data.hazard_spans import HAZARDS_FILE
    from walkaid.data.walk import TRUTH_FILE
    from walkaid.errors import UserError
    from walkaid.replay.inputs import open_input
    from walkaid.replay.metrics import clear_walking
    from walkaid.replay.replay import walk_config
    from walkaid.runtime.faults import first_blind
    from walkaid.runtime.loop import MIN_FRAME_SIDE_PX

    min_side_px = max(MIN_FRAME_SIDE_PX, cfg.image_size // 2)  # as the live loop refuses a frame

    def judged(image, lenses) -> bool:
        """Would the live loop read this frame? Not one too small, or whose lens shows nothing (a cap, darkness)."""
        if min(image.shape[:2]) < min_side_px:
            return False
        rects = ((lens, lens_rect(lens, image.shape[:2])) for lens in lenses)
        return first_blind([(lens, image[y0 : y0 + h, x0 : x0 + w]) for lens, (x0, y0, w, h) in rects]) is None

    read = _WalkFrames()
    for walk_path in walks:
        replay_input = open_input(walk_path, fps)
        walk = replay_input.walk
        fisheye = walk_config(config, replay_input).fisheye
        replay_input.check_channels(cfg.channels, fisheye.lens)
        lenses = model_lenses(fisheye.lens, frame_layout(cfg.channels))
        pre, rows, t_s, seen, looks = None, [], [], [], []  # looks: are its first frames a view of the model's fisheye?
        period_s, next_t_s = 1.0 / config.rate.inference_hz, -math.inf
        for frame in replay_input.frames():
            if frame.t_s < next_t_s - 1e-6:  # a faster video, as the live loop takes it: one frame per tick
                continue
            on_grid = math.isfinite(next_t_s) and frame.t_s - next_t_s < period_s  # else a gap: the grid starts again
            next_t_s = (next_t_s if on_grid else frame.t_s) + period_s
            if pre is None:
                pre = Preprocessor(fisheye, frame.image_bgr.shape[:2], cfg.image_size, layout=frame_layout(cfg.channels),
                                   view=view)
            rows.append(pre.to_uint8(frame.image_bgr))
            t_s.append(frame.t_s)
            seen.append(judged(frame.image_bgr, lenses))
            if seen[-1] and len(looks) < SURROUND_FRAMES:
                looks.append(look(frame.image_bgr, fisheye, frame_layout(cfg.channels)))
        if not rows:
            raise UserError(f"{walk_path}: no frames")
        said = verdict(looks, pre.off_frame_share, fisheye, frame_layout(cfg.channels), pre.frame_shape)
        if said.words:  # it learns this view as clear floor
            (log.error if said.fault else log.warning)("%s: %s", walk_path, said.words)
        t = np.asarray(t_s, np.float64)
        k = np.ones(len(t), bool)
        for a, b in excludes:
            k &= ~((t >= a) & (t <= b))
        spans_file = {"caregiver": HAZARDS_FILE, "simulator": TRUTH_FILE}.get(walk.truth_source) if walk is not None else None
        if spans_file == TRUTH_FILE and not use_simulator_truth:
            spans_file = None
        if spans_file is not None:  # its hazards.csv or truth.csv: what was in the way is no clear floor
            in_way = ~clear_walking(walk.truth, t, history_clear=True)  # as replay scores it, but for the walk's start
            read.by_spans += int((in_way & k).sum())
            k &= ~in_way
            read.spans_names.append(spans_file)
        read.excluded += int((~k).sum())
        read.clear.append(k.copy())  # what the caregiver calls clear walking
        unjudged = k & ~np.asarray(seen)  # no clear floor to learn: the live loop holds such a frame, never reads it
        read.unjudged += int(unjudged.sum())
        k &= ~unjudged
        if walk is not None and np.isfinite(walk.telemetry["speed_mps"]).all():
            k &= speed_rule(walk.telemetry)[: len(k)]
        read.images.append(np.stack(rows))
        read.times.append(t)
        read.keep.append(k)
        read.judged.append(np.asarray(seen, bool))
        read.names.append(str(walk_path))
    for a, b in excludes:  # a range typed in minutes, or for another walk, would leave the obstacle in as clear walking
        if not any(((t >= a) & (t <= b)).any() for t in read.times):
            lengths = ", ".join(f"{name}: {t[0]:.1f}-{t[-1]:.1f} s" for name, t in zip(read.names, read.times))
            raise UserError(f"--exclude {a:g}-{b:g}: no frame falls in it ({lengths}); give seconds from the walk's start")
    return read


def _write_adapted(tuned, out: Path, positives, names: list[str], payload: dict, preprocessing: dict | None, summary: dict,
                   *, seed: int, calibration_frames: int, int8: bool, steps: int, work: Path) -> dict:
    """The adapted model file, exported and verified like `walkaid export` (positives calibrate, the
    held-out part verifies), with what it was adapted on; its checkpoint beside it. Returns the export's figures."""
    import numpy as np

    from walkaid.checkpoint import save_checkpoint
    from walkaid.data.fisheye import uint8_tensor_to_input as as_input  # uint8 -> the network's [-1, 1], as live
    from walkaid.export.frames import FrameSet
    from walkaid.export.script import SAVE_MARGIN_BYTES, checkpoint_metadata, export_model, weights_bytes
    from walkaid.outdir import require_free_space

    rng = np.random.default_rng(seed)
    chosen = np.sort(rng.choice(len(positives.train), size=min(calibration_frames, len(positives.train)), replace=False))
    frames = FrameSet(calibration=[as_input(positives.train[i : i + 1]) for i in chosen],
                      verification=[[as_input(s[i : i + 1]) for i in range(len(s))] for s in positives.holdout],
                      source=f"adaptation walks ({', '.join(names)}): positives calibrate, the held-out part verifies")
    adapt_steps = payload.get("adapt_steps", 0) + steps  # over every adaptation of these weights
    meta = {**checkpoint_metadata(payload, frames), "adapted": summary}
    meta["checkpoint"] = {**meta["checkpoint"], "adapt_steps": adapt_steps}
    if preprocessing:
        meta["preprocessing"] = preprocessing
    # the model (and its check copy) and then the checkpoint: all the room first, so a full disk cannot leave one alone
    require_free_space(out.parent, 3 * weights_bytes(tuned) + 2 * SAVE_MARGIN_BYTES, f"adapting to {out.name} and its checkpoint",
                       advice=f"free some space there and give the same command: it writes them from the fine-tuning, "
                              f"kept in {work.name}; nothing else was written")
    written = export_model(tuned, out, frames, precision="int8" if int8 else "fp32", meta=meta)
    save_checkpoint(checkpoint_beside(out), stage="gonet-t", nets={k: (k, v) for k, v in tuned.items()},
                    **{k: v for k, v in payload.items() if k in ("train_config", "data_fingerprint", "view", "invgen_lambda", "stage_steps")},
                    adapt_steps=adapt_steps, complete=True, adapted=summary,
                    preprocessing=meta["preprocessing"])  # fmt: skip
    return written


def adapt_model(walks: list[str], model: str, out: Path, *, excludes: list[tuple[float, float]], settings,
                config_path: str | None = None, int8: bool = False, calibration_frames: int = 128,
                progress: bool = True, use_simulator_truth: bool = True, fps: float | None = None) -> dict:
    """Adapt ``model`` on ``walks`` and write ``out`` (and its checkpoint beside it); returns the summary.

    ``walkaid adapt`` and ``walkaid evaluate adapt`` both come through here. What a walk's
    hazards.csv or, for a simulated walk, its truth.csv has in the way is left out as replay scores
    it; ``use_simulator_truth=False`` leaves a simulated walk to ``excludes`` alone, as a caregiver
    without the simulator's truth would have it (the adapt benchmark).
    """
    from walkaid.config import load_config
    from walkaid.data.fisheye import View
    from walkaid.errors import UserError
    from walkaid.outdir import NoSpaceError, require_new_file
    from walkaid.replay.inputs import refuse_repeated_walks
    from walkaid.train import adapt
    from walkaid.train.loop import Interrupted, graceful_stop

    refuse_repeated_walks(walks, flag="adapt", why="its frames would count twice")
    out = require_new_file(out)
    if out.suffix != ".pt":  # run, replay and adapt itself take NAME.pt
        raise UserError(f"--out {out}: a model file is named NAME.pt, e.g. home.fp32.pt")
    if checkpoint_beside(out).exists():
        raise UserError(f"--out {out}: its checkpoint {checkpoint_beside(out)} already exists "
                        "(adapt never overwrites a checkpoint; choose a new name)")
    config = load_config(config_path)
    source, metadata, payload, nets = check_adaptable(model)
    preprocessing = (metadata or {}).get("preprocessing") or payload.get("preprocessing")
    if preprocessing:  # the model file's (or an adapted checkpoint's) word on the view overrides the checkpoint's
        payload = {**payload, "view": preprocessing.get("view")}
    cfg = nets["temporal"].cfg
    view = View.from_meta(payload.get("view"))
    if settings.lam is None:  # InvGen's lambda as trained (combined checkpoints may not record it: the cpu preset's 0.3)
        settings = replace(settings, lam=float(payload["invgen_lambda"]) if payload.get("invgen_lambda") is not None else 0.3)

    # (1) the walks' frames, as the live loop would see them, and which of them are positives
    read = _read_walks(walks, config, cfg, view, excludes, use_simulator_truth, fps)
    names = read.names
    positives = adapt.split_positives(read.images, read.times, read.keep, settings, names, read.excluded, read.clear,
                                      by_spans=read.by_spans, spans_files=" and ".join(sorted(set(read.spans_names))),
                                      unjudged=read.unjudged, judged=read.judged)

    # (2) fine-tune, resumably (the work file sits beside --out until the model is written; named by the
    # checkpoint, so home.fp32.pt takes up the fine-tuning of a home.int8.pt whose int8 export was refused)
    # keyed by what the fine-tuning learns from (the frames, however the walks were named, excluded or read through
    # --config), what it starts from and how: a stopped run resumes only work it would redo exactly
    frames_sha256 = hashlib.sha256(positives.train.numpy().tobytes()).hexdigest()
    key = hashlib.sha256(json.dumps([str(source.resolve()), frames_sha256, asdict(settings)]).encode()).hexdigest()[:16]
    work = out.with_name(f".{checkpoint_beside(out).name}.adapt-{key}.pt")
    earlier = out.with_name(f".{out.name}.adapt-{key}.pt")  # the name until session 34: its run is resumed too
    if earlier.is_file() and not work.exists():
        earlier.rename(work)
    for other in sorted(set(out.parent.glob(f".{checkpoint_beside(out).name}.adapt-*.pt")) - {work}):
        log.warning("%s: an interrupted adaptation to %s with other walks or settings, or begun by an older walkaid; "
                    "this one does not resume it, and once this one has written %s that one cannot finish there "
                    "(delete it then)", other, out.name, out.name)
    out.parent.mkdir(parents=True, exist_ok=True)
    with graceful_stop():
        tuned, info = adapt.fine_tune(nets, positives.train, settings, checkpoint=work, progress=progress)

    # (3) the output calibrated on the caregiver's exclusions before the cut, then the operating
    # point on the held-out part, before and after
    tuned, point = _operating_point(nets, tuned, positives, names, shared_excludes=len(names) > 1 and bool(excludes),
                                    settings=settings, config=config)

    # (4) export and verify like `walkaid export`, with what it was adapted on
    summary = {
        "walks": names, "fps": fps, "exclude_s": excludes, "frames": positives.frames, "excluded_frames": positives.excluded,
        "excluded_by_caregiver_frames": read.excluded, "excluded_by_spans_frames": read.by_spans,
        "unjudged_frames": read.unjudged,
        "spans_files": sorted(set(read.spans_names)),  # hazards.csv and/or truth.csv: what left excluded_by_spans_frames out
        "train_frames": int(len(positives.train)), "held_out_frames": int(sum(len(s) for s in positives.holdout)),
        "from_cut_frames": int(positives.from_cut_frames),
        "from_checkpoint": str(source), "settings": asdict(settings), "invgen_lambda": settings.lam,
        "fine_tune": info, **point,
    }
    try:
        with graceful_stop() as stop:  # a stop asked now waits for both files: a model without its checkpoint could not be finished
            written = _write_adapted(tuned, out, positives, names, payload, preprocessing, summary, seed=settings.seed,
                                     calibration_frames=calibration_frames, int8=int8, steps=info["steps"], work=work)
            work.unlink(missing_ok=True)
            if stop.requested:
                raise Interrupted(f"adapt: stopped by {stop.signal_name or 'request'} once {out} and "
                                  f"{checkpoint_beside(out).name} were written")
    except UserError as exc:
        if not int8 or not work.exists() or isinstance(exc, NoSpaceError):  # the float model needs the room too
            raise
        fp32 = checkpoint_beside(out).with_suffix(".fp32.pt")
        raise UserError(f"{exc}; the fine-tuning is kept ({work.name}, {work.stat().st_size / 2**20:.0f} MB): the same "
                        f"command with --out {fp32} and without --int8 writes the float model from it at once") from None

    return {**summary, "precision": written["precision"], "verification": written["verification"]}


# Why the caregiver's excluded ranges do not calibrate or check an adaptation on several walks given --exclude.
SEVERAL_WALKS = ("several walks and --exclude: its ranges apply to each walk, so they are not the hazards of any one walk "
                 "(give each walk a hazards.csv instead)")


def _operating_point(nets: dict, tuned: dict, positives, names: list[str], *, shared_excludes: bool, settings,
                     config) -> tuple[dict, dict]:
    """``tuned`` with its output calibrated and its operating point set, and what the summary records.

    The output is fitted (logit x a + b) to the caregiver's excluded stretches before the cut, then
    shifted so that the held-out part raises no more false alarms than the target, but never so far
    that an excluded stretch the model warned of goes unwarned. Every held-out count, and the floors
    beside it, goes through the live loop over the recorded p, as the benchmark scores it.
    """
    import numpy as np

    from walkaid.config import SENSITIVITY_PRESETS
    from walkaid.runtime.hysteresis import HysteresisSettings
    from walkaid.train import adapt

    standard = HysteresisSettings(**SENSITIVITY_PRESETS["standard"])
    before_cut = [adapt.walk_probabilities(tuned, seq) for seq in positives.before_cut]
    if shared_excludes:
        output_calibration = {"scale": 1.0, "shift": 0.0, "skipped": SEVERAL_WALKS}
    else:
        output_calibration = adapt.fit_output_calibration(before_cut, positives.before_cut_clear, settings, standard)
    scale, shift = output_calibration["scale"], output_calibration["shift"]
    fine_tuned, tuned = tuned, {**tuned, "temporal": adapt.rescale_output(tuned["temporal"], scale=scale, offset=shift)}
    before = [adapt.walk_probabilities(nets, seq) for seq in positives.holdout]
    after = [adapt.walk_probabilities(tuned, seq) for seq in positives.holdout]
    loop = adapt.RecordedLoop(config, standard)
    held = (positives.holdout_t_s, loop, positives.holdout_clear)
    # the excluded stretches of the whole walk, before the cut and after it, as the calibrated model reads them
    kept = {"skipped": SEVERAL_WALKS if shared_excludes else "off", "max_offset": math.inf}
    if settings.keep_caregiver_warnings and not shared_excludes:
        kept = adapt.keep_warnings_offset([adapt.shift_p(p, shift, scale=scale) for p in before_cut] + after,
                                          positives.before_cut_t_s + positives.holdout_t_s, loop,
                                          positives.before_cut_clear + positives.holdout_clear)
    target = (settings.max_false_alarms_per_10min, settings.max_clear_unsafe_fraction)
    unbounded, _ = adapt.choose_offset(after, *held, *target)
    offset, sweep = adapt.choose_offset(after, *held, *target, max_offset=kept["max_offset"])
    kept = {**kept, "max_offset": None if math.isinf(kept["max_offset"]) else kept["max_offset"], "offset_for_target": unbounded}
    tuned["temporal"] = adapt.rescale_output(tuned["temporal"], offset=offset)
    # the whole walk's excluded stretches (one stretch across the cut is one), as the model it started from and the
    # adapted one (as exported) warn of them
    if shared_excludes:
        against = {"skipped": SEVERAL_WALKS, "stretches": 0, "lost": [], "later": []}
    else:
        def whole(before_part: list, after_part: list) -> list:
            return positives.whole_walks(before_part, after_part, len(names))

        original = whole([adapt.walk_probabilities(nets, seq) for seq in positives.before_cut], before)
        adapted = whole([adapt.shift_p(p, shift + offset, scale=scale) for p in before_cut], [adapt.shift_p(p, offset) for p in after])
        walks = sorted(set(positives.before_cut_walk) | set(positives.holdout_walk))
        against = adapt.warnings_against(original, adapted, whole(positives.before_cut_t_s, positives.holdout_t_s), loop,
                                         whole(positives.before_cut_clear, positives.holdout_clear),
                                         walks=[names[w] for w in walks] if len(names) > 1 else None,
                                         fine_tuned=whole(before_cut, [adapt.walk_probabilities(fine_tuned, seq)
                                                                       for seq in positives.holdout]))
    return tuned, {
        "output_calibration": output_calibration, "logit_offset": offset, "offset_sweep": sweep, "caregiver_warnings": kept,
        "warnings_against_original": against,
        "held_out_false_alarms_before": adapt.held_out_false_alarms(before, *held, 0.0),
        "held_out_references": adapt.held_out_references(*held),
        "held_out_mean_p_before": float(np.mean(np.concatenate(before))),
        "held_out_mean_p_after": float(np.mean(adapt.shift_p(np.concatenate(after), offset))),
    }
