"""Adapt a trained GONet+T to the wearer's own building from one guided walk.

GONet learns "safe" from positives alone, and positives are cheap: any stretch of walk where
the way was free. A caregiver walks the wearer's usual routes once with a sighted guide; its
frames are positives except the time ranges the caregiver excludes (anything that was in the
way) and, where the walk has telemetry, the frames the speed rule does not certify. Then:

1. **Fine-tune the reconstruction on them** (positives only, as the paper trains its GAN):
   InvGen and Gen learn to reproduce this building's safe views, with the InvGen loss
   ``(1 - lambda) |I - I'| + lambda |f(I) - f(I')|``; the discriminator stays frozen, so its
   features f keep the meaning the heads were trained on. Each walk is cut in time where the
   last ``holdout_fraction`` of its positives begins; what comes before the cut is learnt from,
   what comes after is held out.
2. **Calibrate the output on the caregiver's word**: fine-tuning teaches the generator this
   building, hazards included, and the frozen head reads the lower residuals everywhere as "more
   traversable" (measured: 9008's benchmark walk, 3 hazards warned before, 1 after). The
   stretches the caregiver excluded are where something was in the way, so before the cut the
   walk holds both classes by the caregiver's word: its frames run through the LSTM as live, and
   the output logit is refitted to them, ``a * logit(p) + b`` (Platt scaling: clear frames
   traversable, excluded frames not, both classes weighed equally, a light ridge towards a = 1,
   b = 0). It is left out, and the output left as it is, without ``min_calibration_frames`` of
   each class, when the output does not already rank clear walking higher (AUC below
   ``min_calibration_auc``), or when the fit would not read clear walking as clear (its median
   p at or below t_exit). With several walks it is left out too: ``--exclude`` applies to each
   of them, so its ranges are not the hazards of any one walk. The clear frames it sees were
   also fine-tuned on, which flatters them; the offset of step 3 is set on frames neither step
   has seen. The GAN and InvGen still learn from positives only.
3. **Set the operating point**: the held-out part is run through the LSTM as live (every frame
   from the cut on, in order), and the temporal head's output bias is raised by the smallest
   logit offset (of ``OFFSET_GRID``) under which the live loop with the standard preset raises at
   most ``max_false_alarms_per_10min`` there, counted as the benchmark counts them
   (:mod:`walkaid.replay.metrics`): each unbroken spell of UNSAFE during clear walking, however the
   alarm began. The loop is the one ``walkaid tune``, ``walkaid replay`` and ``walkaid evaluate warnings``
   score recorded p with (:mod:`walkaid.replay.recorded`: a camera gap, a model error, the ticks'
   timing and the fault handling count as they do live), and so are the floors printed beside the
   figures (always UNSAFE, never UNSAFE) and the caregiver's warnings below. Clear walking is the
   frames the caregiver did not exclude (whether or not the speed rule certified them: turns,
   slowing down), from ``CLEAR_GRACE_S`` after an excluded stretch on, so an alarm a hazard raised
   may end a moment after it; a tick without a frame (a camera gap) takes the word of the frame
   before it. It also spends at most
   ``max_clear_unsafe_fraction`` of the clear walking UNSAFE (measured, when only onsets were
   counted: a calibrated model that entered UNSAFE at a hazard and never left it raised no false
   alarm and spent 44% of a building's clear walking UNSAFE). Shifting
   the output bias shifts logit(p) exactly, so the offset is found from one pass of the LSTM.
   The offset is never negative: a minute of held-out walking without an alarm cannot show that
   a more sensitive model would stay quiet (measured: offsets down to -4 that met the target
   there raised 6-15 false alarms per 10 minutes on another walk of the same building,
   `docs/results/README.md`, "Adapting"). Only the calibration of step 2 may make the model
   more sensitive, and it is fitted to the caregiver's hazards, not to a quiet minute.
   Nor may the offset silence the caregiver's hazards (``keep_caregiver_warnings``, one walk):
   it stops below the first offset under which an excluded stretch that the model warns of at
   offset 0 (the loop UNSAFE at any of its frames, before the cut or after it) is no longer warned of,
   and the false-alarm target is then missed, and reported (measured: building 9009 warned of 2
   hazards of its benchmark walk before adapting and of none after, at offset +2.50).

Steps 2 and 3 act on the head's output Linear alone (its weight times a, its bias times a plus
b and the offset), so the exported model is the same network with other numbers in it.

Training is resumable (a checkpoint every ``checkpoint_steps`` steps, the augmentation and
batch order drawn from (seed, step)), so a resumed run equals an uninterrupted one.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from walkaid.errors import UserError
from walkaid.horizon import CLEAR_GRACE_S
from walkaid.metrics import rank_auc
from walkaid.outdir import atomic_file
from walkaid.replay.metrics import false_alarm_starts, frame_intervals_s, quiet_for

log = logging.getLogger(__name__)
# The standard preset's numbers come from the config; held-out parts are scored through the live loop (RecordedLoop).
OFFSET_GRID = np.round(np.arange(0.0, 4.01, 0.25), 2)  # logit offsets tried, smallest first
LATER_WARNING_S = 1.0  # a caregiver's hazard warned of this much later than before adapting is reported (1.2 m of walking)


class TooLittleToLearn(UserError):
    """A walk refused for too little clear walking to learn from: a longer walk may do."""


@dataclass(frozen=True)
class AdaptSettings:
    steps: int = 400  # optimizer steps of the fine-tuning
    batch_size: int = 32
    lr: float = 5e-5  # Adam, a quarter of the training rate: a nudge, not a new model
    lam: float | None = None  # InvGen's lambda; None = the one the model was trained with (filled in before fine_tune)
    holdout_fraction: float = 0.25
    min_positives: int = 90  # 30 s at 3 Hz
    max_excluded_fraction: float = 0.5
    max_false_alarms_per_10min: float = 1.0
    max_clear_unsafe_fraction: float = 0.05  # of the held-out clear walking spent UNSAFE
    keep_caregiver_warnings: bool = True  # the offset never silences an excluded stretch the model warned of
    min_calibration_frames: int = 30  # excluded (and clear) frames before the cut the calibration needs
    min_calibration_auc: float = 0.6  # how well the output must already tell excluded from clear to be calibrated
    calibration_l2: float = 1.0  # ridge per frame pulling the calibration's (a, b) towards (1, 0)
    checkpoint_steps: int = 50
    seed: int = 0


@dataclass
class Positives:
    """The frames adaptation learns from (uint8 (N, C, S, S)) and the held-out ones, in walk order."""

    train: torch.Tensor
    holdout: list[torch.Tensor]  # one (n, C, S, S) sequence per walk: every frame from the cut on
    holdout_t_s: list[np.ndarray]
    holdout_clear: list[np.ndarray]  # bool per held-out frame: not excluded by the caregiver
    frames: int  # frames read
    excluded: int  # frames left out (excluded ranges, uncertified by the speed rule)
    before_cut: list[torch.Tensor]  # one (n, C, S, S) sequence per walk: every frame before the cut, excluded ones too
    before_cut_clear: list[np.ndarray]  # bool per frame before the cut: not excluded by the caregiver
    before_cut_t_s: list[np.ndarray]
    holdout_walk: list[int]  # which walk (its index in the walks given) each held-out sequence is of
    before_cut_walk: list[int]
    from_cut_frames: int = 0  # frames from each walk's cut to its end, those the live loop would not read among them

    def whole_walks(self, before_cut: list, holdout: list, walks: int) -> list[np.ndarray]:
        """Per walk given: its part before the cut and its held-out part joined again (``before_cut`` and
        ``holdout`` are per-frame arrays in the order of those fields), so a stretch across the cut is one."""
        parts: list[list] = [[] for _ in range(walks)]
        for w, x in [*zip(self.before_cut_walk, before_cut), *zip(self.holdout_walk, holdout)]:
            parts[w].append(np.asarray(x))
        return [np.concatenate(x) for x in parts if x]


def parse_time_range(text: str) -> tuple[float, float]:
    """``"12.5-14.0"`` -> (12.5, 14.0) seconds (plain decimals, as a hazards.csv takes them); one clear line for anything else."""
    from walkaid.data.hazard_spans import SECONDS_PATTERN

    parts = text.split("-", 1)
    if len(parts) == 2 and all(SECONDS_PATTERN.match(v.strip()) for v in parts):
        a, b = (float(v) for v in parts)
    else:
        a = b = math.nan
    if not (math.isfinite(a) and math.isfinite(b)) or a < 0 or b <= a:
        comma = " (a decimal point, not a comma: 12.5-16)" if "," in text else ""
        raise UserError(f"--exclude must be START-END in seconds of the walk with 0 <= START < END{comma}, got {text!r}")
    return a, b


def split_positives(images: list[np.ndarray], t_s: list[np.ndarray], keep: list[np.ndarray],
                    settings: AdaptSettings, names: list[str], excluded: int = 0,
                    clear: list[np.ndarray] | None = None, by_spans: int = 0, spans_files: str = "hazards.csv",
                    unjudged: int = 0, judged: list[np.ndarray] | None = None) -> Positives:
    """Per walk: the kept frames before the cut are learnt from, every frame after it is held out.

    The cut is where the last ``holdout_fraction`` of the kept frames begins. ``clear`` marks the
    frames the caregiver did not exclude (default: the kept ones); ``excluded`` counts those the
    caregiver's ranges leave out (the rest of what ``keep`` drops is what the speed rule does not
    certify, or ``unjudged`` frames the live loop would not read; ``by_spans`` of them the walks'
    ``spans_files`` leave out): a walk mostly excluded is refused, in one line. ``judged`` marks per
    walk the frames the live loop would read: the others are left out of the held-out and before-cut
    sequences too, a gap in the frames as live (no p, no LSTM step, not scored as clear walking).
    """
    clear = clear if clear is not None else keep
    train, holdout, holdout_t, holdout_clear, before, before_clear, before_t = [], [], [], [], [], [], []
    holdout_walk, before_walk = [], []
    frames = sum(len(k) for k in keep)
    kept = sum(int(k.sum()) for k in keep)
    if frames and excluded / frames > settings.max_excluded_fraction:
        spans = (f", {by_spans} by the walk's {spans_files} (what was in the way and the time around it that replay "
                 "does not count as clear walking)") if by_spans else ""
        raise TooLittleToLearn(f"{', '.join(names)}: {excluded} of {frames} frames are excluded (more than "
                        f"{settings.max_excluded_fraction:.0%}: {excluded - by_spans} by --exclude{spans}): record a walk "
                        "with more clear walking, or exclude only what was in the way")
    from_cut = 0
    for w, (x, t, k, c) in enumerate(zip(images, t_s, keep, clear)):
        read = np.flatnonzero(np.asarray(judged[w], bool)) if judged is not None else np.arange(len(x))
        x, t, k, c = x[read], t[read], np.asarray(k)[read], np.asarray(c)[read]
        idx = np.flatnonzero(k)
        cut = int(round(len(idx) * (1 - settings.holdout_fraction)))
        train.append(x[idx[:cut]])
        start = idx[cut] if cut < len(idx) else len(x)
        from_cut += len(images[w]) - read[start] if start < len(x) else 0
        if start:
            before.append(torch.from_numpy(x[:start]).permute(0, 3, 1, 2).contiguous())
            before_clear.append(np.asarray(c[:start], bool))
            before_t.append(t[:start])
            before_walk.append(w)
        if cut < len(idx):
            holdout.append(torch.from_numpy(x[start:]).permute(0, 3, 1, 2).contiguous())
            holdout_t.append(t[start:])
            holdout_clear.append(np.asarray(c[start:], bool))
            holdout_walk.append(w)
    n_train = sum(len(a) for a in train)
    if n_train < settings.min_positives or not holdout:
        unread = f" and {unjudged} of {frames} frames the live loop would not read (no picture, or too small)" if unjudged else ""
        raise TooLittleToLearn(f"{', '.join(names)}: {n_train} frames to learn from and {sum(len(h) for h in holdout)} held out, "
                        f"after exclusions{unread}; adaptation needs at least {settings.min_positives} and some held out "
                        f"(about {settings.min_positives / 3 / (1 - settings.holdout_fraction):.0f} s of clear walking at 3 Hz): "
                        "record a longer walk, with more of it clear")
    train_images = torch.from_numpy(np.concatenate(train)).permute(0, 3, 1, 2).contiguous()
    return Positives(train_images, holdout, holdout_t, holdout_clear, frames, frames - kept, before, before_clear, before_t,
                     holdout_walk, before_walk, from_cut)


def fine_tune(nets: dict[str, nn.Module], positives: torch.Tensor, settings: AdaptSettings,
              checkpoint: Path | None = None, progress: bool = True) -> tuple[dict[str, nn.Module], dict]:
    """InvGen and Gen fine-tuned on ``positives`` (uint8), Dis frozen, with ``settings.lam``; resumes from ``checkpoint``."""
    from tqdm import tqdm

    from walkaid.train.augment import augment, step_rng
    from walkaid.train.config import AugmentSettings
    from walkaid.train.data import to_float
    from walkaid.train.loop import STOP, Interrupted

    if settings.lam is None:
        raise ValueError("fine_tune needs settings.lam: the lambda the model's InvGen was trained with")
    lam = settings.lam

    nets = {k: copy.deepcopy(v) for k, v in nets.items()}
    gen, invgen, dis = nets["gen"], nets["invgen"], nets["dis"]
    dis.eval().requires_grad_(False)
    gen.eval().requires_grad_(True)  # BatchNorm keeps the statistics of training: a few hundred images would move them too far
    invgen.train().requires_grad_(True)
    params = list(invgen.parameters()) + list(gen.parameters())
    opt = torch.optim.Adam(params, lr=settings.lr, betas=(0.5, 0.999))
    step, losses, started = 0, [], time.monotonic()
    if checkpoint is not None and checkpoint.is_file():
        state = torch.load(checkpoint, weights_only=True)
        gen.load_state_dict(state["gen"])
        invgen.load_state_dict(state["invgen"])
        opt.load_state_dict(state["optimizer"])
        step, losses = int(state["step"]), list(state["losses"])
        if step > settings.steps:
            raise ValueError(f"{checkpoint}: holds {step} fine-tuning steps, more than the {settings.steps} asked for")
        log.info("resuming the fine-tuning of %s at step %d of %d", checkpoint, step, settings.steps)
    resumed_at_step = step
    aug = AugmentSettings()

    def save() -> None:
        if checkpoint is not None:
            with atomic_file(checkpoint) as tmp:
                torch.save({"gen": gen.state_dict(), "invgen": invgen.state_dict(), "optimizer": opt.state_dict(),
                            "step": step, "losses": losses}, tmp)

    with tqdm(total=settings.steps, initial=step, desc="adapt", unit="step", disable=not progress, dynamic_ncols=True) as bar:
        while step < settings.steps:
            rng = step_rng(settings.seed, step, 300)
            idx = rng.choice(len(positives), size=min(settings.batch_size, len(positives)), replace=False)
            x = to_float(augment(positives[np.sort(idx)], rng, aug))
            xr = gen(invgen(x))
            loss = (1 - lam) * (x - xr).abs().mean() + lam * (dis.features(x) - dis.features(xr)).abs().mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            losses.append(loss.item())
            bar.update(1)
            if STOP.requested:
                save()
                kept = f" (the fine-tuning so far is in {checkpoint}: delete it to start afresh)" if checkpoint else ""
                raise Interrupted(f"adapt: stopped by {STOP.signal_name or 'request'} at step {step}; "
                                  f"the same command again resumes{kept}")
            if step % settings.checkpoint_steps == 0 or step == settings.steps:
                save()
    for net in nets.values():
        net.eval()
    return nets, {"steps": step, "resumed_at_step": resumed_at_step, "loss_first": losses[0] if losses else None,
                  "loss_last": float(np.mean(losses[-10:])) if losses else None,
                  "elapsed_s": round(time.monotonic() - started, 1)}


@torch.no_grad()
def walk_probabilities(nets: dict[str, nn.Module], sequence: torch.Tensor) -> np.ndarray:
    """p of each frame of one walk (uint8 (n, C, S, S)), the LSTM run from its initial state as live."""
    from walkaid.nets import FeatureExtractor
    from walkaid.train.data import to_float

    extractor = FeatureExtractor(nets["gen"], nets["invgen"], nets["dis"]).eval()
    head = nets["temporal"].eval()
    embedded = torch.cat([head.embed(extractor(to_float(sequence[s : s + 64]))) for s in range(0, len(sequence), 64)])
    return head.forward_embedded(embedded.unsqueeze(0))[0][0].numpy().astype(np.float64)


class RecordedLoop:
    """The live loop over a recorded p(t) (:mod:`walkaid.replay.recorded`): the yardstick ``walkaid tune``,
    ``walkaid replay`` and ``walkaid evaluate warnings`` score p with, here with the hysteresis ``settings``
    and the rest (camera, rate, scheduler) of ``config``.

    Each held-out walk is one trace: its frames at their walk times, each answered with its p (NaN: a
    model error), so a camera gap, a model error and the ticks' timing count as they count live and
    in the benchmark, not as a bare hysteresis over the frames would have them.
    """

    def __init__(self, config, settings):
        from walkaid.replay.recorded import recorded_parts

        self.config, self.settings = config, settings
        self.parts = recorded_parts(config)

    def ticks(self, p: np.ndarray, t_s: np.ndarray) -> dict[str, np.ndarray]:
        """:func:`walkaid.replay.recorded.simulate_ticks` of frames 0..n-1 at ``t_s`` (walk seconds) with p ``p``."""
        from walkaid.replay.recorded import Trace, simulate_ticks

        p, t_s = np.asarray(p, np.float64), np.asarray(t_s, np.float64)
        if not len(t_s):
            return {"t_s": np.zeros(0), "frame": np.zeros(0, np.int64), "p": np.zeros(0), "unsafe": np.zeros(0, bool)}
        trace = Trace("held-out part", np.arange(len(t_s)), t_s, p, None, float(t_s[0]))  # no truth: adapt scores clear walking by the caregiver's word
        # the search replays each walk dozens of times: its camera gaps and model errors are not news each time
        runtime_log = logging.getLogger("walkaid.runtime")
        level = runtime_log.level
        runtime_log.setLevel(logging.CRITICAL)
        try:
            return simulate_ticks(trace, self.config, self.settings, self.parts)
        finally:
            runtime_log.setLevel(level)


def latest_frame(t_s: np.ndarray, at_t_s: np.ndarray) -> np.ndarray:
    """Per time of ``at_t_s``: the index of the latest frame of ``t_s`` (sorted) at or before it (0 before the first)."""
    k = np.searchsorted(np.asarray(t_s, np.float64), np.asarray(at_t_s, np.float64) + 1e-6, side="right") - 1
    return np.maximum(k, 0)


def scored_clear(t_s: np.ndarray, clear: np.ndarray | None = None, at_t_s: np.ndarray | None = None) -> np.ndarray:
    """bool per time of ``at_t_s`` (default: per frame, at ``t_s``): the clear walking false alarms are
    counted in, as the benchmark counts them (:mod:`walkaid.replay.metrics`): the latest frame at or
    before it is one the caregiver did not exclude, at least ``CLEAR_GRACE_S`` after the last one they
    did (an alarm a hazard raised may end a moment after it). A loop tick without a frame of its own (a
    camera gap) takes the word of the frame before it."""
    t_s = np.asarray(t_s, np.float64)
    at = t_s if at_t_s is None else np.asarray(at_t_s, np.float64)
    if clear is None:
        return np.ones(len(at), bool)
    clear = np.asarray(clear, bool)
    if not len(t_s):
        return np.zeros(len(at), bool)
    return clear[latest_frame(t_s, at)] & quiet_for(t_s[~clear], at, CLEAR_GRACE_S)


def alarms(p: np.ndarray, t_s: np.ndarray, loop: RecordedLoop, clear: np.ndarray | None = None) -> tuple[int, float, float]:
    """p(t) (frames at their walk times) through the live loop, scored on the ticks :func:`scored_clear` calls
    clear walking: (false alarms, seconds of that clear walking spent UNSAFE, its seconds), as the
    benchmark counts them (:func:`walkaid.replay.metrics.evaluate`): a false alarm is each stretch of clear
    walking spent UNSAFE, however the alarm began; a tick stands for the time to the next one."""
    ticks = loop.ticks(p, t_s)
    scored = scored_clear(t_s, clear, ticks["t_s"])
    unsafe = ticks["unsafe"]
    intervals = frame_intervals_s(ticks["t_s"])
    return (int(false_alarm_starts(unsafe, scored).sum()), float(np.sum(intervals[scored & unsafe])),
            float(np.sum(intervals[scored])))


def held_out_false_alarms(probabilities: list[np.ndarray], t_s: list[np.ndarray], loop: RecordedLoop,
                          clear: list[np.ndarray] | None, offset: float) -> dict:
    """The held-out walks with ``offset`` added to logit(p), through the live loop (:func:`alarms`): false
    alarms (the count and the rate per 10 min of clear walking) and the share of clear walking spent
    UNSAFE, counted as the benchmark does."""
    clear = clear if clear is not None else [None] * len(t_s)
    counted = [alarms(shift_p(p, offset), t, loop, c) for p, t, c in zip(probabilities, t_s, clear)]
    count, unsafe_s, seconds = (sum(c[i] for c in counted) for i in range(3))
    return {"logit_offset": float(offset), "false_alarms": count, "per_10min": count / seconds * 600.0 if seconds > 0 else math.nan,
            "clear_unsafe_fraction": unsafe_s / seconds if seconds > 0 else math.nan}


def held_out_references(t_s: list[np.ndarray], loop: RecordedLoop, clear: list[np.ndarray] | None) -> dict[str, dict]:
    """:func:`held_out_false_alarms` of the two floors and the ceiling on the held-out walks, through the same
    loop at the same frames (as :func:`walkaid.replay.recorded.reference_rows` runs them): always UNSAFE
    (p = 0), never UNSAFE (p = 1) and the caregiver's word (p = 1 where they did not exclude, else 0).
    With the caregiver's ranges, each also says how many of their stretches it warns of (:func:`warned_spans`)."""
    word = [np.asarray(c, np.float64) for c in clear] if clear is not None else [np.ones(len(t)) for t in t_s]
    rows = {"always_unsafe": [np.zeros(len(t)) for t in t_s], "never_unsafe": [np.ones(len(t)) for t in t_s],
            "caregiver": word}
    out = {name: held_out_false_alarms(p, t_s, loop, clear, 0.0) for name, p in rows.items()}
    if clear is not None:
        for name, p in rows.items():
            warned = warned_spans(p, t_s, loop, clear, 0.0)
            out[name].update(excluded_stretches=len(warned), excluded_stretches_warned=sum(warned))
    return out


def choose_offset(probabilities: list[np.ndarray], t_s: list[np.ndarray], loop: RecordedLoop, clear: list[np.ndarray] | None,
                  max_per_10min: float, max_clear_unsafe_fraction: float = 1.0,
                  max_offset: float = math.inf) -> tuple[float, list[dict]]:
    """The smallest logit offset (of OFFSET_GRID, up to ``max_offset``) meeting the targets on the held-out walks.

    The targets: at most ``max_per_10min`` false alarms, and at most ``max_clear_unsafe_fraction``
    of the clear walking spent UNSAFE (an alarm that begins at a hazard and never ends raises no
    false alarm, but the wearer hears it all the same), each through the live loop
    (:func:`held_out_false_alarms`). Returns the offset and the rows tried; the most lenient offset
    allowed when none meets them, and 0 when the held-out walks hold no clear walking to count them in.
    The search stops at the first offset that meets them: at most ``len(OFFSET_GRID)`` runs of the
    loop per walk (measured: about 8 ms for 225 frames, 75 s at 3 Hz).
    """
    rows = []
    for b in OFFSET_GRID[OFFSET_GRID <= max_offset]:
        rows.append(held_out_false_alarms(probabilities, t_s, loop, clear, b))
        if math.isnan(rows[-1]["per_10min"]):  # no clear walking to count false alarms in: no case for a shift
            return 0.0, rows
        if rows[-1]["per_10min"] <= max_per_10min and rows[-1]["clear_unsafe_fraction"] <= max_clear_unsafe_fraction:
            return float(b), rows
    return rows[-1]["logit_offset"], rows


def excluded_spans(clear: np.ndarray) -> list[tuple[int, int]]:
    """The [start, end) frame ranges the caregiver excluded (each a stretch where something was in the way)."""
    edges = np.flatnonzero(np.diff(np.r_[0, (~np.asarray(clear, bool)).astype(np.int8), 0]))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def first_warnings(probabilities: list[np.ndarray], t_s: list[np.ndarray], loop: RecordedLoop,
                   clear: list[np.ndarray]) -> list[tuple[float, float, float | None]]:
    """Per excluded stretch of every walk, in order: (its first frame's time, its last one's, the first tick
    at which the live loop (:class:`RecordedLoop`) is UNSAFE whose latest frame is one of its frames, or None)."""
    found = []
    for p, t, c in zip(probabilities, t_s, clear):
        ticks = loop.ticks(p, t)
        at = latest_frame(t, ticks["t_s"])
        for a, b in excluded_spans(c):
            unsafe = np.flatnonzero(ticks["unsafe"] & (at >= a) & (at < b))
            found.append((float(t[a]), float(t[b - 1]), float(ticks["t_s"][unsafe[0]]) if len(unsafe) else None))
    return found


def warned_spans(probabilities: list[np.ndarray], t_s: list[np.ndarray], loop: RecordedLoop, clear: list[np.ndarray],
                 offset: float) -> list[bool]:
    """Per excluded stretch of every walk, in order: whether the live loop (:class:`RecordedLoop`) is UNSAFE
    at any tick whose latest frame is one of its frames, with ``offset`` added to logit(p)."""
    return [first is not None for *_, first in first_warnings([shift_p(p, offset) for p in probabilities], t_s, loop, clear)]


def warnings_against(original: list[np.ndarray], adapted: list[np.ndarray], t_s: list[np.ndarray], loop: RecordedLoop,
                     clear: list[np.ndarray], later_s: float = LATER_WARNING_S, walks: list[str] | None = None,
                     fine_tuned: list[np.ndarray] | None = None) -> dict:
    """The adapted model's warnings of the excluded stretches beside those of the model it started from
    (both p as exported, through the live loop): which it no longer warns of, and which it warns of more
    than ``later_s`` later. Fine-tuning and calibration, not only the offset, can delay a warning: with
    ``fine_tuned`` (the fine-tuned model's p before its output was calibrated and shifted), each such
    stretch says which (``by``: "fine-tuning" if the fine-tuned model alone loses or delays it too, else
    "output": its calibration and shift). With ``walks`` (one name per sequence), each names its walk."""
    lost, later, was_warned, now_warned = [], [], [], []
    for i, (p_before, p_after, t, c) in enumerate(zip(original, adapted, t_s, clear)):
        named = {"walk": walks[i]} if walks else {}
        tuned_at = [w for *_, w in first_warnings([fine_tuned[i]], [t], loop, [c])] if fine_tuned else None
        for k, ((a, b, was), (_, _, now)) in enumerate(zip(first_warnings([p_before], [t], loop, [c]),
                                                           first_warnings([p_after], [t], loop, [c]))):
            was_warned.append(was is not None)
            now_warned.append(now is not None)
            if was is None or (now is not None and now - was <= later_s):
                continue
            if tuned_at is not None:
                by_tuning = tuned_at[k] is None or tuned_at[k] - was > later_s
                named_by = {**named, "by": "fine-tuning" if by_tuning else "output"}
            else:
                named_by = named
            if now is None:
                lost.append({**named_by, "stretch_s": [a, b], "warned_at_s": was})
            else:
                later.append({**named_by, "stretch_s": [a, b], "warned_at_s": was, "now_at_s": now})
    return {"stretches": len(was_warned), "warned_before": sum(was_warned), "warned_after": sum(now_warned),
            "lost": lost, "later": later, "later_s": later_s}


def keep_warnings_offset(probabilities: list[np.ndarray], t_s: list[np.ndarray], loop: RecordedLoop,
                         clear: list[np.ndarray]) -> dict:
    """The largest logit offset (of OFFSET_GRID) under which every excluded stretch the model warns of
    at offset 0 is still warned of, and each offset below it too (through the live loop, :func:`warned_spans`).

    A positive offset raises p everywhere, so it can only take warnings away; the caregiver's
    exclusions say where something was in the way, and the operating point must not silence
    them. Returns ``{"stretches", "warned", "max_offset"}`` (``warned``: at offset 0).
    """
    at_zero = warned_spans(probabilities, t_s, loop, clear, 0.0)
    cap = float(OFFSET_GRID[0])
    for b in OFFSET_GRID[1:]:
        if warned_spans(probabilities, t_s, loop, clear, float(b)) != at_zero:
            break
        cap = float(b)
    return {"stretches": len(at_zero), "warned": int(sum(at_zero)), "max_offset": cap if any(at_zero) else math.inf}


def logit(p: np.ndarray) -> np.ndarray:
    """log(p / (1 - p)), p clipped to [1e-7, 1 - 1e-7] (a saturated float32 p reads as about +-16)."""
    p = np.clip(np.asarray(p, np.float64), 1e-7, 1 - 1e-7)
    return np.log(p / (1 - p))


def sigmoid(z: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(-z)), written with tanh so that large |z| does not overflow."""
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(z, np.float64)))


def shift_p(p: np.ndarray, offset: float, *, scale: float = 1.0) -> np.ndarray:
    """p after its logit is scaled by ``scale`` and ``offset`` added (what :func:`rescale_output` gives)."""
    return sigmoid(scale * logit(p) + offset)


def fit_output_calibration(probabilities: list[np.ndarray], clear: list[np.ndarray], settings: AdaptSettings,
                           hysteresis) -> dict:
    """Platt scaling of the output on the caregiver's word: (a, b) with p' = sigmoid(a logit(p) + b).

    ``clear`` marks the frames the caregiver did not exclude (traversable); the excluded ones are
    the other class; both classes weigh half. A ridge of ``calibration_l2`` per frame pulls
    (a, b) towards (1, 0), the output as it is; damped Newton steps. Returns
    ``{"scale": a, "shift": b, ...}``, or ``{"scale": 1, "shift": 0, "skipped": why, ...}`` when
    the fit would not mean what it says: too few frames of a class, an output that does not rank
    clear walking above the excluded stretches (AUC below ``min_calibration_auc``), or a fit under
    which clear walking would not read as clear (its median p' at or below ``hysteresis.t_exit``,
    so an alarm would never end).
    """
    x = logit(np.concatenate(probabilities)) if probabilities else np.zeros(0)
    y = np.concatenate(clear).astype(bool) if clear else np.zeros(0, bool)
    positives, negatives = int(y.sum()), int((~y).sum())
    result = {"scale": 1.0, "shift": 0.0, "clear_frames": positives, "excluded_frames": negatives}
    if min(positives, negatives) < settings.min_calibration_frames:
        return {**result, "skipped": f"{negatives} excluded and {positives} clear frames before the held-out part; "
                                     f"the calibration needs {settings.min_calibration_frames} of each"}
    auc = float(rank_auc(x[y], x[~y]))
    result["auc"] = auc
    if auc < settings.min_calibration_auc:
        return {**result, "skipped": f"the output ranks clear walking above the excluded stretches with AUC {auc:.2f} "
                                     f"(at least {settings.min_calibration_auc} needed; a constant ranks at 0.5, the caregiver's "
                                     f"word at 1): too little to calibrate on"}
    features = np.c_[x, np.ones(len(x))]
    target = y.astype(np.float64)
    weight = np.where(y, 0.5 / positives, 0.5 / negatives)
    ridge, prior = settings.calibration_l2 / len(x), np.array([1.0, 0.0])

    def loss(w: np.ndarray) -> float:  # the weighted log loss plus the ridge
        z = features @ w
        return float(weight @ (np.logaddexp(0.0, z) - target * z) + 0.5 * ridge * np.sum((w - prior) ** 2))

    w = prior.copy()
    for _ in range(100):  # Newton's method, each step halved until the loss falls (plain Newton can diverge here)
        p = sigmoid(features @ w)
        grad = features.T @ (weight * (p - target)) + ridge * (w - prior)
        hess = (features * (weight * p * (1 - p))[:, None]).T @ features + ridge * np.eye(2)
        step, current = np.linalg.solve(hess, grad), loss(w)
        for _ in range(60):
            if np.isfinite(step).all() and loss(w - step) <= current:
                break
            step = step / 2
        else:
            break  # no step lowers the loss: w is as good as it gets
        w = w - step
        if np.abs(step).max() < 1e-9:
            break
    result.update(scale=float(w[0]), shift=float(w[1]))
    clear_median = float(np.median(sigmoid(w[0] * x[y] + w[1])))
    if not (w[0] > 0 and clear_median > hysteresis.t_exit):
        return {**result, "scale": 1.0, "shift": 0.0, "fitted": [float(w[0]), float(w[1])],
                "skipped": f"the fit (logit x {w[0]:.2f} {w[1]:+.2f}) would put clear walking at a median p of "
                           f"{clear_median:.2f}, not above t_exit {hysteresis.t_exit}: left as it is"}
    return result


def rescale_output(temporal: nn.Module, *, scale: float = 1.0, offset: float = 0.0) -> nn.Module:
    """A copy of the temporal head whose output logit is ``scale * logit + offset``."""
    head = copy.deepcopy(temporal)
    with torch.no_grad():
        head.out.weight *= scale
        head.out.bias.mul_(scale).add_(offset)
    return head
