"""``walkaid tune``: choose the hysteresis settings for a wearer's walks without re-running the network.

1. Each walk is replayed once through the live loop to record p(t) (cached under the cache
   folder, keyed by the walk, the model file and the settings that change p).
2. Every candidate setting (a grid of t_enter, t_exit, dwell_enter_s, dwell_exit_s, plus the
   three presets) is run through the *same loop* again, with the recorded p standing in for
   the network: a :class:`RecordedModel` answers each frame with its recorded p. So faults,
   the "ready" sound, sound priorities and the scheduler's repeat rhythm behave exactly as
   live (but for a camera-view fault, which moves sounds and never the hysteresis scored), and a
   sweep costs milliseconds per walk-minute instead of a network pass.
3. Each setting is scored with :mod:`walkaid.replay.metrics`, summed over the walks; the
   recommendation is the setting with the fewest false alarms among those missing at most
   ``--max-missed`` hazards (ties: less clear walking spent UNSAFE, the longer median lead,
   then a preset). UNSAFE% in the table is the share of clear walking spent UNSAFE.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import math
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from walkaid import __version__
from walkaid.config import SENSITIVITY_PRESETS, parse_config
from walkaid.errors import UserError
from walkaid.outdir import atomic_file, atomic_write_text, require_new_file
from walkaid.replay.cache import file_sha256
from walkaid.resources import cache_dir
from walkaid.replay.inputs import ReplayInput, open_input, refuse_repeated_walks
from walkaid.replay.metrics import FEW_CLEAR_MIN, REFERENCES, Definitions, definitions_for, evaluate, find_encounters
from walkaid.replay.recorded import Trace, recorded_p, recorded_parts, reference_rows, simulate_ticks
from walkaid.runtime.hysteresis import HysteresisSettings

log = logging.getLogger(__name__)

T_ENTER_GRID = (0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7)
T_EXIT_GAP_GRID = (0.1, 0.2)  # t_exit = t_enter + gap
DWELL_ENTER_GRID_S = (0.0, 0.3, 0.6, 1.0)
DWELL_EXIT_GRID_S = (0.5, 1.0, 2.0)
TABLE_ROWS = 12


@dataclass(frozen=True)
class Candidate:
    settings: HysteresisSettings
    preset: str | None = None


@dataclass
class Score:
    candidate: Candidate
    hazards: int
    missed: int
    false_alarms: int
    clear_walking_s: float
    leads_s: list[float]
    clear_unsafe_s: float = 0.0  # of the clear walking, how long the aid was UNSAFE
    walls: int = 0  # walls met head-on: scored apart, shown, not tuned for (the benchmark's definitions)
    walls_missed: int = 0

    @property
    def clear_time_unsafe_fraction(self) -> float:
        return self.clear_unsafe_s / self.clear_walking_s if self.clear_walking_s > 0 else math.nan

    @property
    def false_alarms_per_10min(self) -> float:
        return self.false_alarms / self.clear_walking_s * 600.0 if self.clear_walking_s > 0 else math.nan

    @property
    def lead_s_median(self) -> float:
        return float(np.median(self.leads_s)) if self.leads_s else math.nan


def candidates() -> list[Candidate]:
    """The three presets, then the grid (settings with t_exit >= 1 are left out)."""
    out = [Candidate(HysteresisSettings(**values), name) for name, values in SENSITIVITY_PRESETS.items()]
    seen = {c.settings for c in out}
    for t_enter, gap, dwell_enter_s, dwell_exit_s in itertools.product(T_ENTER_GRID, T_EXIT_GAP_GRID, DWELL_ENTER_GRID_S, DWELL_EXIT_GRID_S):
        t_exit = round(t_enter + gap, 4)
        if t_exit >= 1.0:
            continue
        settings = HysteresisSettings(t_enter, t_exit, dwell_enter_s, dwell_exit_s)
        if settings not in seen:
            seen.add(settings)
            out.append(Candidate(settings))
    return out


# --------------------------------------------------------------------------- (1) p(t) once per walk


class _TraceObserver:
    def __init__(self) -> None:
        self.frame: list[int] = []
        self.source_t_s: list[float] = []
        self.p: list[float] = []

    def __call__(self, record) -> None:
        if record.frame_index is not None:
            self.frame.append(record.frame_index)
            self.source_t_s.append(record.source_t_s)
            self.p.append(recorded_p(record))


TRACE_FORMAT = 4  # 4: a frame not inferred keeps why (recorded.HELD_P); 1 stored NaN, a model error, for it
# What a recorded p(t) depends on beside the walk, the model and the config: which frames reach
# the model and how (the loop, its fault rules, the sources, the preprocessing).
TRACE_CODE = ("runtime/loop.py", "runtime/faults.py", "runtime/sources.py", "runtime/inputs.py", "runtime/model.py",
              "replay/inputs.py", "replay/recorded.py", "data/fisheye.py", "data/walk.py", "modelfile.py")


def _trace_key(replay_input: ReplayInput, config, model_path: str) -> str:
    walk_dir = replay_input.path
    digest = hashlib.sha256()
    for name in ("walk.yaml", "telemetry.csv", "truth.csv"):
        digest.update((walk_dir / name).read_bytes() if (walk_dir / name).exists() else b"-")
    video = walk_dir / "video.mp4"
    digest.update(str(video.stat().st_size if video.exists() else replay_input.frame_count).encode())
    digest.update(file_sha256(model_path).encode())
    digest.update(json.dumps([config.fisheye.model_dump(), config.rate.inference_hz, config.camera.lost_after_s,
                              config.camera.frozen_after_s, __version__, TRACE_FORMAT]).encode())
    package = Path(__file__).resolve().parents[1]
    for source in TRACE_CODE:  # p(t) recorded by another loop or preprocessing is not reused
        digest.update((package / source).read_bytes())
    return digest.hexdigest()[:32]


SCORED_WALKS = "a recorded walk folder holding a truth.csv (walkaid simulate) or a caregiver's hazards.csv (a walk of walkaid run --record)"


def open_scored_walk(walk_path: str | Path) -> ReplayInput:
    """A walk with ground truth to score warnings against, or one line saying what it lacks."""
    replay_input = open_input(walk_path, allowed_words=SCORED_WALKS)
    if replay_input.walk is None:  # a video or a folder of images: no times a hazards file could name
        what = "a video" if replay_input.kind == "video" else "a folder of images"
        raise UserError(f"{walk_path}: {what} carries no truth to score against; record it as a walk (walkaid run "
                        f"--camera {walk_path} --record WALK) and put a hazards.csv in WALK (see the README)")
    if replay_input.truth is None:
        raise UserError(f"{walk_path}: no truth.csv or hazards.csv; tune scores warnings against the simulator's truth "
                        "or a caregiver's hazard spans (hazards.csv: start_s,end_s,what; see the README)")
    return replay_input


def open_scored_walks(walks: Sequence[str | Path]) -> list[ReplayInput]:
    """Every --walks entry opened (once each: a walk given twice would count its hazards twice)."""
    refuse_repeated_walks(walks)
    return [open_scored_walk(w) for w in walks]


def record_trace(walk_path: str | Path, config, model, model_path: str, use_cache: bool = True,
                 replay_input: ReplayInput | None = None) -> Trace:
    """p(t) of one walk through the live loop, from the cache when this walk and model were seen before.

    ``replay_input``: the walk already opened (:func:`open_scored_walk`), else it is opened here.
    """
    from walkaid.replay.replay import walk_config
    from walkaid.runtime.audio import NullSink
    from walkaid.runtime.clock import VirtualClock
    from walkaid.runtime.loop import Loop, build_loop_parts

    replay_input = replay_input or open_scored_walk(walk_path)
    config = walk_config(config, replay_input)
    replay_input.check_model(model, config.fisheye.lens)
    cache_file = cache_dir() / "tune" / f"{_trace_key(replay_input, config, model_path)}.npz"
    if use_cache and cache_file.exists():
        try:
            with np.load(cache_file) as data:
                frame, source_t_s, p = data["frame"], data["source_t_s"], data["p"]
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:  # damaged: recorded again
            log.warning("%s: the cached p(t) %s is unreadable (%s): recording it again", walk_path, cache_file, exc)
        else:
            log.info("%s: p(t) from the cache %s", walk_path, cache_file)
            return Trace(str(walk_path), frame, source_t_s, p, replay_input.truth, replay_input.first_t_s)
    clock = VirtualClock(start_s=replay_input.first_t_s)
    observer = _TraceObserver()
    source = replay_input.make_source(clock)
    loop = Loop(source=source, clock=clock, observers=[observer],
                **build_loop_parts(config, model=model, sink=NullSink(), clock=clock))
    source.open()
    try:
        loop.start(config.rate.inference_hz)
    finally:
        source.close()
    if nothing := loop.summary.nothing_inferred():  # nothing to tune on: not a walk where the aid stayed quiet
        raise UserError(f"{walk_path}: {nothing}")
    trace = Trace(str(walk_path), np.asarray(observer.frame, np.int64), np.asarray(observer.source_t_s, np.float64),
                  np.asarray(observer.p, np.float64), replay_input.truth, replay_input.first_t_s)
    cache_file.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(cache_file, suffix=".tmp.npz") as tmp:  # np.savez adds .npz to a name without it
        np.savez(tmp, frame=trace.frame, source_t_s=trace.source_t_s, p=trace.p)
    return trace


def sudden_lines(traces: Sequence[Trace], inputs: Sequence[ReplayInput]) -> list[str]:
    """Per walk, its encounters not scored because they came into the way too late for any warning (as
    replay names them): they do not depend on the settings, so they are said once, not per setting."""
    from walkaid.replay.report import sudden_lines as walk_lines

    d = Definitions()
    lines = []
    for trace, replay_input in zip(traces, inputs):
        sudden = [asdict(e) for e in find_encounters(trace.truth, d) if e.sudden]
        source = replay_input.walk.truth_source if replay_input.walk is not None else None
        lines += [f"{trace.name}: {line}" for line in walk_lines({"sudden": sudden, "definitions": asdict(d)}, source)]
    return lines


# --------------------------------------------------------------------------- (2) the same loop, recorded p (walkaid.replay.recorded)


def score(candidate: Candidate, traces: Sequence[Trace], config, parts: dict[str, Any]) -> Score:
    hazards = missed = false_alarms = walls = walls_missed = 0
    free_s = unsafe_s = 0.0
    leads: list[float] = []
    for trace in traces:
        m = evaluate(truth=trace.truth, definitions=definitions_for(candidate.settings.dwell_exit_s, config.rate.inference_hz),
                     **simulate_ticks(trace, config, candidate.settings, parts))
        hazards += m["hazards_scored"]
        missed += m["hazards_missed"]
        false_alarms += m["false_alarms"]
        free_s += m["clear_walking_s"]
        unsafe_s += (m["clear_time_unsafe_fraction"] or 0.0) * m["clear_walking_s"]
        leads += [e["lead_s"] for e in m["encounters"] if e["warned"] and not e["wall"]]
        walls += m["walls_scored"]
        walls_missed += m["walls_scored"] - m["walls_warned"]
    return Score(candidate, hazards, missed, false_alarms, free_s, leads, unsafe_s, walls, walls_missed)


# With --max-false-alarms, a setting also counts as quiet only when the aid spends at most this
# share of clear walking UNSAFE (an alarm that never ends raises only one false alarm per stretch
# of clear walking, however long the stretch).
QUIET_UNSAFE_FRACTION = 0.1


def recommend(scores: Sequence[Score], max_missed: int, max_false_alarms: float | None = None) -> tuple[Score, bool]:
    """The best score and whether it meets the target.

    By default the target is ``max_missed``: the fewest false alarms among settings missing at
    most that many hazards (else the fewest misses). With ``max_false_alarms`` (per 10 min of
    clear walking) it is the other way round: the fewest misses, then the longest lead, among
    settings that quiet (else the fewest false alarms).
    """
    def rank(s: Score):
        fa, unsafe, lead = s.false_alarms_per_10min, s.clear_time_unsafe_fraction, s.lead_s_median
        # An alarm that never ends raises one false alarm per stretch: the time spent UNSAFE while clear counts too.
        # No clear walking under a setting (its exit dwell outlasts every clear stretch): nothing shows it quiet.
        return (fa if math.isfinite(fa) else math.inf, round(unsafe, 2) if math.isfinite(unsafe) else math.inf,
                -(lead if math.isfinite(lead) else -1e9), s.candidate.preset is None)

    if max_false_alarms is not None:
        def quiet(s: Score) -> bool:
            fa, unsafe = s.false_alarms_per_10min, s.clear_time_unsafe_fraction
            return math.isfinite(fa) and fa <= max_false_alarms + 1e-9 and unsafe <= QUIET_UNSAFE_FRACTION

        def warns(s: Score):
            lead = s.lead_s_median
            return (s.missed, -(lead if math.isfinite(lead) else -1e9), rank(s))

        calm = [s for s in scores if quiet(s)]
        return (min(calm, key=warns), True) if calm else (min(scores, key=rank), False)
    meeting = [s for s in scores if s.missed <= max_missed]
    if meeting:
        return min(meeting, key=rank), True
    fewest = min(s.missed for s in scores)
    return min((s for s in scores if s.missed == fewest), key=rank), False


def noisy_note(best: Score, max_false_alarms: float | None = None) -> str | None:
    """A word when even the recommended setting keeps the aid UNSAFE for much of the clear walking (naming
    --max-false-alarms only when it was not given: given, no setting was that quiet)."""
    unsafe = best.clear_time_unsafe_fraction
    if not (math.isfinite(unsafe) and unsafe > QUIET_UNSAFE_FRACTION):
        return None
    trade = ", or --max-false-alarms trades missed hazards for quiet" if max_false_alarms is None else ""
    return (f"NOTE: even this setting spends {100 * unsafe:.0f}% of the clear walking UNSAFE: the model does not tell "
            "this place's clear walking from its hazards, which no hysteresis mends; adapting it to the place "
            f"(`walkaid adapt`) may{trade}")


def notes(best: Score, met: bool, max_missed: int, max_false_alarms: float | None) -> list[str]:
    """What the console and the snippet say about the recommended setting: the limit no setting met, and
    :func:`noisy_note`."""
    out = []
    if not met and max_false_alarms is not None:
        out.append(f"NOTE: {quiet_shortfall(best, max_false_alarms)}: recommending it")
    elif not met:
        out.append(f"NOTE: no setting misses at most {max_missed} hazard(s); recommending the one that misses fewest "
                   f"({best.missed})")
    return out + [n for n in (few_clear_note(best), noisy_note(best, max_false_alarms)) if n]


def few_clear_note(best: Score) -> str | None:
    """A word when the walks hold too little clear walking for their false-alarm rates to mean much."""
    minutes = best.clear_walking_s / 60.0
    if minutes >= FEW_CLEAR_MIN:
        return None
    if minutes == 0:  # the others had some: this setting's exit dwell outlasts every stretch of it
        return "NOTE: no clear walking is long enough for this setting's exit dwell: its false alarms were not counted"
    return (f"NOTE: only {minutes:.1f} min of clear walking: one false alarm is {10.0 / minutes:.1f} per 10 min, so "
            f"the false-alarm rates say little; tune on walks with at least {FEW_CLEAR_MIN:g} min of it")


def quiet_shortfall(best: Score, max_false_alarms: float) -> str:
    """Why no setting met ``--max-false-alarms``, with the quietest one's figures (both limits count)."""
    fa, unsafe = best.false_alarms_per_10min, best.clear_time_unsafe_fraction
    return (f"no setting stays under {max_false_alarms:g} false alarms per 10 min with at most "
            f"{100 * QUIET_UNSAFE_FRACTION:g}% of clear walking UNSAFE; the quietest has {fa:.1f} false alarms per 10 min "
            f"and {100 * unsafe:.1f}% of clear walking UNSAFE")


def pareto(scores: Sequence[Score]) -> list[Score]:
    """Settings no other beats on all of: fewer misses, fewer false alarms, longer median lead."""
    def key(s: Score):
        lead, unsafe = s.lead_s_median, s.clear_time_unsafe_fraction
        return (s.missed, s.false_alarms_per_10min if math.isfinite(s.false_alarms_per_10min) else 0.0,
                round(unsafe, 2) if math.isfinite(unsafe) else 0.0, -(lead if math.isfinite(lead) else -1e9))

    keys = [key(s) for s in scores]
    front = []
    for i, k in enumerate(keys):
        dominated = any(all(o <= v for o, v in zip(other, k)) and other != k for other in keys)
        if not dominated:
            front.append(scores[i])
    unique: dict[tuple, Score] = {}
    for s in sorted(front, key=lambda s: s.candidate.preset is None):  # a preset stands for its equals
        unique.setdefault(key(s), s)
    return sorted(unique.values(), key=key)


# --------------------------------------------------------------------------- (3) table, plot, snippet


def format_table(rows: Sequence[Score], best: Score) -> str:
    head = (f"{'t_enter':>7} {'t_exit':>6} {'dwell_in':>8} {'dwell_out':>9} {'missed':>8} {'lead_s':>6} {'FA/10min':>8} "
            f"{'UNSAFE%':>7} {'walls missed':>12}  preset")
    lines = [head]
    for s in rows:
        c = s.candidate.settings
        lead = f"{s.lead_s_median:6.1f}" if math.isfinite(s.lead_s_median) else f"{'-':>6}"
        fa = f"{s.false_alarms_per_10min:8.1f}" if math.isfinite(s.false_alarms_per_10min) else f"{'-':>8}"
        mark = "  <- recommended" if s is best else ""
        unsafe = f"{100 * s.clear_time_unsafe_fraction:7.1f}" if math.isfinite(s.clear_time_unsafe_fraction) else f"{'-':>7}"
        lines.append(f"{c.t_enter:7.2f} {c.t_exit:6.2f} {c.dwell_enter_s:8.1f} {c.dwell_exit_s:9.1f} "
                     f"{s.missed:>3}/{s.hazards:<4} {lead} {fa} {unsafe} {f'{s.walls_missed}/{s.walls}':>12}  "
                     f"{s.candidate.preset or ''}{mark}")
    return "\n".join(lines)


def plot_tradeoff(path: Path, scores: Sequence[Score], best: Score, references: dict[str, dict] | None = None) -> Path:
    """Missed hazards against false alarms, a point per setting (the presets named), the recommended one
    starred, and the ceiling and both floors (:func:`reference_scores`) marked on the same axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fa = np.array([s.false_alarms_per_10min for s in scores], float)
    missed = np.array([s.missed for s in scores], float)
    lead = np.array([s.lead_s_median for s in scores], float)
    rng = np.random.default_rng(0)  # a little vertical jitter: many settings share a miss count
    jitter = rng.uniform(-0.15, 0.15, len(scores))
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=100)
    # a setting whose false alarms could not be counted (its exit dwell outlasts every clear stretch) is not drawn at 0
    points = ax.scatter(fa, missed + jitter, c=np.nan_to_num(lead), cmap="viridis", s=18, alpha=0.8)
    fig.colorbar(points, ax=ax, label="median lead time (s)")
    presets = [s for s in scores if s.candidate.preset and math.isfinite(s.false_alarms_per_10min)]
    for k, s in enumerate(presets):  # labels stacked apart: two presets often share a point
        ax.annotate(s.candidate.preset, (s.false_alarms_per_10min, s.missed), fontsize=8,
                    xytext=(6, 6 + 10 * k), textcoords="offset points", arrowprops={"arrowstyle": "-", "lw": 0.5})
        ax.plot(s.false_alarms_per_10min, s.missed, "s", mfc="none", mec="black", ms=8)
    if math.isfinite(best.false_alarms_per_10min):  # an uncounted rate is not drawn at 0 (few_clear_note says so)
        ax.plot(best.false_alarms_per_10min, best.missed, "*", color="tab:red", ms=16, label="recommended")
    for (key, title), marker in zip(REFERENCES.items(), ("P", "X", "D")):
        m = (references or {}).get(key)
        if m is not None and m["false_alarms_per_10min"] is not None:
            ax.plot(m["false_alarms_per_10min"], m["hazards_missed"], marker, color="0.3", ms=9, mfc="none", label=title)
    uncounted = int(np.sum(~np.isfinite(fa)))
    ax.set_xlabel("false alarms per 10 min of clear walking"
                  + (f" ({uncounted} settings not drawn: their false alarms could not be counted)" if uncounted else ""))
    ax.set_ylabel(f"missed hazards (of {best.hazards})")
    ax.set_yticks(range(best.hazards + 1) if best.hazards <= 12 else ax.get_yticks())
    ax.set_ylim(-0.5, best.hazards + 0.5)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def reference_scores(traces: Sequence[Trace], config, settings: HysteresisSettings) -> dict[str, dict]:
    """The ceiling and both floors on the same walks, at ``settings``, through the same loop as the table's rows."""
    from walkaid.replay.metrics import combine

    parts = recorded_parts(config)
    per_walk = [reference_rows(t, config, settings, parts) for t in traces]
    return {key: combine([w[key] for w in per_walk]) for key in REFERENCES}


def reference_lines(references: dict[str, dict]) -> str:
    """:func:`reference_scores` as the lines printed under the table."""
    lines = ["beside it, on the same walks and definitions, at the recommended setting:"]
    for key, title in REFERENCES.items():
        m = references[key]
        fa, unsafe = m["false_alarms_per_10min"], m["clear_time_unsafe_fraction"]
        walls = f" ({m['walls_scored'] - m['walls_warned']} of {m['walls_scored']} walls)" if m["walls_scored"] else ""
        lead = f", median lead {m['lead_s_median']:.1f} s" if m.get("lead_s_median") is not None else ""
        lines.append(f"  {title}: {m['hazards_missed']} of {m['hazards_scored']} missed{walls}{lead}, "
                     + (f"{fa:.1f} false alarms per 10 min, UNSAFE {100 * unsafe:.1f}%" if fa is not None else "no clear walking"))
    return "\n".join(lines)


def snippet_text(best: Score, met: bool, max_missed: int, walks: Sequence[str], model_path: str,
                 max_false_alarms: float | None = None) -> str:
    s = best.candidate.settings
    lead = f"{best.lead_s_median:.1f} s" if math.isfinite(best.lead_s_median) else "n/a"
    fa = f"{best.false_alarms_per_10min:.1f}" if math.isfinite(best.false_alarms_per_10min) else "n/a"
    lines = [
        "# Warning settings recommended by `walkaid tune` (paste into the walkaid config).",
        f"# Walks: {', '.join(walks)}",
        f"# Model: {model_path}",
        f"# On these walks: {best.missed} of {best.hazards} hazards missed ({best.walls_missed} of {best.walls} walls "
        f"met head-on), median lead {lead}, "
        f"{fa} false alarms per 10 min of clear walking"
        + (f", {100 * best.clear_time_unsafe_fraction:.1f}% of it UNSAFE." if math.isfinite(best.clear_time_unsafe_fraction) else "."),
    ]
    lines += [f"# {note}." for note in notes(best, met, max_missed, max_false_alarms)]
    lines += [
        "hysteresis:",
        "  # the four values below override the preset",
        f"  sensitivity: {best.candidate.preset or 'standard'}",
        "  # become UNSAFE when p(traversable) stays below this; higher = more sensitive",
        f"  t_enter: {s.t_enter:g}",
        "  # SAFE again when p stays above this",
        f"  t_exit: {s.t_exit:g}",
        "  # seconds p must stay below t_enter before the warning; shorter = earlier warnings, more false alarms",
        f"  dwell_enter_s: {s.dwell_enter_s:g}",
        "  # seconds p must stay above t_exit before the all-clear",
        f"  dwell_exit_s: {s.dwell_exit_s:g}",
    ]
    return "\n".join(lines) + "\n"


def run_tune(walks: Sequence[str], config, *, out_path: str, max_missed: int = 0, force: bool = False,
             max_false_alarms: float | None = None) -> int:
    """``walkaid tune``; prints the table and writes the snippet and its plot."""
    from walkaid.runtime.audio import NullSink
    from walkaid.runtime.loop import build_loop_parts
    from walkaid.runtime.model import load_model, resolve_model_path

    out = Path(out_path)
    if max_missed < 0:
        raise UserError(f"--max-missed must be >= 0, got {max_missed}")
    if max_false_alarms is not None and not (0 <= max_false_alarms < 1e6):
        raise UserError(f"--max-false-alarms must be >= 0 (per 10 minutes of clear walking), got {max_false_alarms:g}")
    if out.is_dir():
        raise UserError(f"--out {out}: is a folder; the snippet is one file, e.g. {out / 'tuned.yaml'}")
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise UserError(f"--out {out}: the snippet is YAML; name it something.yaml")
    require_new_file(out, force=force)
    require_new_file(out.with_suffix(".png"), f"--out {out}: its plot", force=force)
    inputs = open_scored_walks(walks)  # before the model loads: a wrong walk is one line, and said first
    model_path = config.model.path  # as the config says it, for the snippet; the file found from it keys the cache
    model = load_model(model_path, threads=config.model.threads)
    traces = [record_trace(w, config, model, str(resolve_model_path(model_path)), replay_input=i) for w, i in zip(walks, inputs)]
    parts = recorded_parts(config)
    scores = [score(c, traces, config, parts) for c in candidates()]
    sudden = sudden_lines(traces, inputs)
    if scores[0].hazards == 0:
        walls = (f"; {scores[0].walls} wall(s) met head-on, which are scored apart and not tuned for (the wearer's cane "
                 "finds a wall; the settings are tuned for what it may not: objects, people, glass, drops)") if scores[0].walls else ""
        raise UserError(f"the walks have no hazard the walker approached to within 1 m from far enough to be warned: "
                        f"nothing to tune for ({', '.join(walks)}){walls}" + "".join(f"; {line}" for line in sudden))
    if not any(s.clear_walking_s > 0 for s in scores):
        d = Definitions()
        raise UserError(f"the walks have no clear walking (nothing in the corridor within {d.horizon_m + d.clear_margin_m:.1f} m "
                        f"for {d.clear_grace_s:g} s): no false alarm can be counted, and tune would recommend the setting "
                        f"that alarms most; add a walk with clear walking in it ({', '.join(walks)})")
    best, met = recommend(scores, max_missed, max_false_alarms)
    front = pareto(scores)
    shown = [s for s in scores if s.candidate.preset] + [s for s in front if not s.candidate.preset][:TABLE_ROWS]
    if best not in shown:
        shown.append(best)
    walls = f" (and {best.walls} walls met head-on, scored apart: shown, not tuned for)" if best.walls else ""
    print(f"{len(scores)} settings on {len(walks)} walk(s), {best.hazards} hazard encounters{walls}, "
          f"{best.clear_walking_s / 60:.1f} min of clear walking")
    for line in sudden:
        print(line)
    print(format_table(shown, best))
    references = reference_scores(traces, config, best.candidate.settings)
    print(reference_lines(references))
    for note in notes(best, met, max_missed, max_false_alarms):
        print(note)
    text = snippet_text(best, met, max_missed, [str(w) for w in walks], model_path, max_false_alarms)
    parse_config(text, str(out))  # the snippet must pass `walkaid config check`
    out.parent.mkdir(parents=True, exist_ok=True)
    plot = out.with_suffix(".png")
    with atomic_file(plot, suffix=".tmp.png") as tmp:  # first: a plot that cannot be written leaves no snippet behind
        plot_tradeoff(tmp, scores, best, references)
    try:
        atomic_write_text(out, text)
    except BaseException:
        plot.unlink(missing_ok=True)  # not a plot without its snippet: the same command again starts clean
        raise
    print(f"wrote {out} (and the trade-off plot {plot})")
    return 0


