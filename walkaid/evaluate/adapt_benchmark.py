"""``walkaid evaluate adapt``: does adapting to a building from one guided walk help there?

Per unseen building (a simulator seed):

1. a **guided walk**: another walk through the same building (``walk_seed = seed + 500000``,
   ``guided_s`` long, the wearer walker at the benchmark's camera height). It is adapted on as a
   caregiver would: its clear walking only, i.e. every stretch where something is within the
   horizon in the walking corridor is excluded (padded by ``EXCLUDE_PAD_S`` each side), and the
   speed rule applies as to any recorded walk. Hazards take much of a walk, so the refusal of a
   "mostly excluded" walk (meant for a caregiver's mistake) is lifted here. A building whose
   guided walk still leaves too little to learn from is walked again, once, for
   ``RETRY_FACTOR`` times as long (the same start, walking on; at most ``MAX_GUIDED_S``), as the
   refusal (how much clear walking adapt needs) would lead a caregiver to; refused again, it is
   reported as refused, its "after" equal to its "before". Any other error stops the run;
2. ``walkaid adapt`` on it (the same function, :func:`walkaid.train.adapt_commands.adapt_model`);
3. the **benchmark walk** of that building (the one ``walkaid evaluate warnings`` scores, a
   different start and route) scored with the model before and after, with the same floors and
   ceiling (always / never UNSAFE, the truth as p) as the warnings benchmark.

The claim under test (issue "Adapt"): after adapting, false alarms on clear walking fall, and
every building warns of at least as many hazards as before, within one.

Guided walks and adapted models are cached (``walkaid.resources.cache_dir``), so a stopped run
resumes at the building it was on. The models are keyed by the model file, the settings and a
hash of the adapting code (:data:`ADAPTING_CODE`), so other code adapts again.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from typing import Any
from pathlib import Path

import numpy as np

from walkaid.errors import UserError
from walkaid.jsonsafe import json_safe
from walkaid.runtime.signals import map_in_workers

FORMAT = "walkaid-adapt/1"  # results.json's format, by which `evaluate --out` knows this suite's folder
GUIDED_WALK_SEED_OFFSET = 500000
# What an adapted model depends on beside its inputs: a cached one adapted by other code is not reused.
ADAPTING_CODE = ("walkaid/train", "walkaid/replay", "walkaid/runtime", "walkaid/data", "walkaid/nets", "walkaid/export",
                 "walkaid/checkpoint.py", "walkaid/modelfile.py", "walkaid/config.py", "walkaid/configbase.py", "walkaid/horizon.py",
                 "walkaid/metrics.py")
EXCLUDE_PAD_S = 1.0
RETRY_FACTOR = 2.0  # a refused guided walk is walked again this many times as long, once
MIN_GUIDED_S, MAX_GUIDED_S = 60.0, 1800.0  # --guided-seconds, and the longest walk walked again
ROWS = ("before", "after", "oracle", "always_unsafe", "never_unsafe")
TITLES = {"before": "model before adapting", "after": "model after adapting", "oracle": "oracle (truth as p)",
          "always_unsafe": "always UNSAFE (p = 0)", "never_unsafe": "never UNSAFE (p = 1)"}


def guided_walk(seed: int, duration_s: float, camera_height_m: float) -> Path:
    """The cached guided walk through building ``seed`` (simulated now if missing)."""
    from walkaid.data.sim import SIM_VERSION
    from walkaid.data.sim.simulate import SimSettings, cached_walk
    from walkaid.resources import cache_dir

    walk_seed = seed + GUIDED_WALK_SEED_OFFSET
    path = cache_dir() / "adapt" / f"guided-{seed}-w{walk_seed}-{duration_s:g}s-{camera_height_m:g}m-{SIM_VERSION}"
    return cached_walk(path, seed, SimSettings(seconds=duration_s, camera_height_m=camera_height_m), walk_seed=walk_seed)


def guided_lengths_s(guided_s: float) -> list[float]:
    """The guided walk's lengths to try in turn: the one asked for, then (if refused) ``RETRY_FACTOR`` times it, at
    most :data:`MAX_GUIDED_S`."""
    again = min(guided_s * RETRY_FACTOR, MAX_GUIDED_S)
    return [guided_s, again] if again > guided_s else [guided_s]


def caregiver_excludes(t_s: np.ndarray, traversable: np.ndarray, pad_s: float = EXCLUDE_PAD_S) -> list[tuple[float, float]]:
    """The time ranges a caregiver would exclude: every run of not-traversable frames, padded, merged."""
    ranges: list[list[float]] = []
    blocked = np.flatnonzero(np.asarray(traversable) == 0)
    for i in blocked:
        a, b = max(0.0, float(t_s[i]) - pad_s), float(t_s[i]) + pad_s
        if ranges and a <= ranges[-1][1]:
            ranges[-1][1] = b
        else:
            ranges.append([a, b])
    return [(a, b) for a, b in ranges]


@dataclass(frozen=True)
class _BuildingJob:
    """One building's work, as a worker process receives it."""

    seed: int
    model_file: str
    model_key: str  # the model file's hash: part of the cached adapted model's name
    settings: Any  # AdaptSettings
    settings_key: str  # the settings', config's and adapting code's hash
    guided_s: float
    walk_duration_s: float
    camera_height_m: float
    config_path: str | None


def _adapt_building(job: _BuildingJob) -> dict:
    """One building: its guided walk adapted on (cached), its benchmark walk scored before and after (runs in a worker)."""
    from walkaid.data.walk import open_walk
    from walkaid.evaluate.warning_benchmark import WalkSpec, score_walk
    from walkaid.horizon import truth_traversable
    from walkaid.outdir import atomic_write_text
    from walkaid.resources import cache_dir
    from walkaid.threads import use_threads
    from walkaid.train.adapt import TooLittleToLearn
    from walkaid.train.adapt_commands import adapt_model, checkpoint_beside

    use_threads(1)
    refused_walks: list[dict] = []  # the guided walks refused before the one adapted on
    for guided_s in guided_lengths_s(job.guided_s):
        guided = guided_walk(job.seed, guided_s, job.camera_height_m)
        walk = open_walk(guided)
        excludes = caregiver_excludes(walk.truth["t_s"], truth_traversable(walk.truth))
        excludes_key = hashlib.sha256(json.dumps(excludes).encode()).hexdigest()[:6]  # the caregiver's word, as padded
        name = f"{job.model_key}-{job.seed}-{guided_s:g}s-{job.camera_height_m:g}m-{job.settings_key}-{excludes_key}.fp32.pt"
        adapted = cache_dir() / "adapt" / "models" / name
        summary_file = adapted.with_suffix(".json")
        adapted.parent.mkdir(parents=True, exist_ok=True)
        if not summary_file.is_file():  # a run stopped before its summary: start the building afresh
            adapted.unlink(missing_ok=True)
            checkpoint_beside(adapted).unlink(missing_ok=True)
            try:
                # a caregiver has no simulator truth: the guided walk's hazards are the excludes above alone
                summary = adapt_model([str(guided)], job.model_file, adapted, excludes=excludes, settings=job.settings,
                                      config_path=job.config_path, progress=False, use_simulator_truth=False)
            except TooLittleToLearn as error:  # reported, not fatal (any other error is: the same in every building)
                summary = {"refused": str(error)}
            atomic_write_text(summary_file, json.dumps(summary, default=str))
        summary = json.loads(summary_file.read_text())
        if "refused" not in summary:
            break
        refused_walks.append({"guided_s": guided_s, "refused": summary["refused"]})
    spec = WalkSpec(job.seed, job.walk_duration_s, job.camera_height_m)
    before = score_walk((spec, job.model_file, job.config_path))
    after = before if "refused" in summary else score_walk((spec, str(adapted), job.config_path))
    return {"seed": job.seed, "building": before["building"], "guided_walk": str(guided), "guided_s": guided_s,
            "refused_walks": refused_walks, "excluded_s": excludes,
            "refused": ("; ".join(f"{r['guided_s']:g} s walk: {r['refused']}" for r in refused_walks)
                        if "refused" in summary else None),
            "train_frames": summary.get("train_frames", 0),
            "held_out_frames": summary.get("held_out_frames", 0),
            "output_calibration": summary.get("output_calibration"), "logit_offset": summary.get("logit_offset"),
            "caregiver_warnings": summary.get("caregiver_warnings"),
            "fine_tune_s": summary.get("fine_tune", {}).get("elapsed_s"),
            "scored_model_files": {"before": before["model_file"], "after": after["model_file"]},  # a refused one: before's
            "rows": {"before": before["model"], "after": after["model"],
                     **{r: before[r] for r in ("oracle", "always_unsafe", "never_unsafe")}}}


def run_adapt_benchmark(model_path: str | None, out_dir: str | Path, *, command: str, seeds: list[int],
                        guided_s: float = 180.0, walk_duration_s: float = 300.0, camera_height_m: float = 1.0,
                        steps: int = 400, config_path: str | None = None, settings=None, jobs: int | None = 1) -> Path:
    """Adapt per building and score before/after; writes results.json and results.md in ``out_dir``.

    ``settings`` (an :class:`~walkaid.train.adapt.AdaptSettings`) replaces the default of ``steps``
    steps with the "mostly excluded" refusal lifted. ``jobs`` buildings are adapted at once, each
    in its own process on one thread (None: one per core); the results do not depend on it.
    """
    from walkaid.config import load_config
    from walkaid.evaluate.runs import code_hash
    from walkaid.evaluate.warning_benchmark import check_walk
    from walkaid.outdir import atomic_write_text
    from walkaid.replay.metrics import combine
    from walkaid.runtime.model import load_model, resolve_model_path
    from walkaid.train.adapt import AdaptSettings
    from walkaid.train.adapt_commands import check_adaptable

    if not MIN_GUIDED_S <= guided_s <= MAX_GUIDED_S:
        raise UserError(f"--guided-seconds must be {MIN_GUIDED_S:g} to {MAX_GUIDED_S:g}, got {guided_s:g}")
    if steps < 1:
        raise UserError(f"--steps must be at least 1, got {steps}")
    check_walk(walk_duration_s, camera_height_m)
    config = load_config(config_path)  # a bad config fails now, not in every building's worker
    model_file = str(resolve_model_path(model_path or config.model.path))  # as its help says: the config's model
    load_model(model_file, threads=1)  # a bad model fails before minutes of simulation,
    check_adaptable(model_file)  # and so does one adapt cannot fine-tune
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    settings = settings or AdaptSettings(steps=steps, max_excluded_fraction=1.0)
    model_key = hashlib.sha256(Path(model_file).read_bytes()).hexdigest()[:12]
    # the adapted model depends on the settings, on the config (its fisheye section reads the frames) and
    # on the code that adapts (a cached model adapted by other code is not reused)
    config_text = Path(config_path).read_text() if config_path else ""
    settings_key = hashlib.sha256(json.dumps([asdict(settings), config_text, code_hash(ADAPTING_CODE)],
                                             sort_keys=True).encode()).hexdigest()[:8]
    work = [_BuildingJob(seed, model_file, model_key, settings, settings_key, guided_s, walk_duration_s, camera_height_m,
                         config_path) for seed in seeds]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(seeds)))
    per_building = map_in_workers(_adapt_building, work, jobs, desc="evaluate adapt", unit="building")
    results = {
        "format": FORMAT, "command": command, "model_file": model_file, "seeds": seeds, "guided_s": guided_s,
        "seconds": walk_duration_s, "camera_height_m": camera_height_m, "steps": settings.steps, "settings": asdict(settings),
        "exclude_pad_s": EXCLUDE_PAD_S, "guided_retry_factor": RETRY_FACTOR,
        "guided_walk_seed_offset": GUIDED_WALK_SEED_OFFSET,
        "pooled": {row: combine([b["rows"][row] for b in per_building]) for row in ROWS},
        "per_building": [{**{k: v for k, v in b.items() if k != "rows"},
                          **{row: {k: b["rows"][row][k] for k in ("hazards_scored", "hazards_warned", "warned_fraction",
                                                                  "walls_scored", "walls_warned_fraction", "clear_walking_min",
                                                                  "false_alarms", "false_alarms_per_10min",
                                                                  "clear_time_unsafe_fraction")}
                             for row in ROWS}} for b in per_building],
    }
    results = json_safe(results, digits=4)
    out.mkdir(parents=True, exist_ok=True)
    text = results_markdown(results)
    atomic_write_text(out / "results.md", text)  # results.json last: a folder holding it holds the whole set
    atomic_write_text(out / "results.json", json.dumps(results, indent=1) + "\n")
    print(text.split("\n## ")[0])
    return out / "results.md"


def _pct(value) -> str:
    return "–" if value is None else f"{100 * value:.1f}%"


def _num(value) -> str:
    return "–" if value is None else f"{value:.2f}"


def _times(factor: float) -> str:
    return "twice" if factor == 2 else f"{factor:g} times"


def _calibration(c: dict | None) -> str:
    """The output calibration of one building: "logit x a + b", or why there was none."""
    if not c:
        return "–"
    return "none" if "skipped" in c else f"x {c['scale']:.2f} {c['shift']:+.2f}"


def kept_warnings(building: dict) -> bool:
    """After adapting, the building warns of at least as many hazards as before, within one (a refused
    adaptation, scored as before, is not counted: see :func:`kept_line`)."""
    return building["after"]["hazards_warned"] >= building["before"]["hazards_warned"] - 1


def kept_line(buildings: list[dict]) -> str:
    """The claim's count over the buildings that were adapted, the refused ones named apart."""
    adapted = [b for b in buildings if not b.get("refused")]
    refused = len(buildings) - len(adapted)
    again = sum(bool(b.get("refused_walks")) for b in adapted)
    notes = ([f"{again} of them on a guided walk walked again"] if again else []) + (
        [f"{refused} refused, not counted: scored as before"] if refused else [])
    silent = sum(kept_warnings({"before": b["before"], "after": {"hazards_warned": 0}}) for b in adapted)
    return (f"Buildings that warn of at least as many hazards after as before, within one: **{sum(map(kept_warnings, adapted))} "
            f"of {len(adapted)} adapted**" + (f" ({'; '.join(notes)})" if notes else "")
            + f". A weak criterion: a model never UNSAFE after adapting would keep {silent} of them, always UNSAFE all "
            f"{len(adapted)}; the warned counts and the false alarms say more.")


def bounded(building: dict) -> bool:
    """The false-alarm shift was stopped short to keep the guided walk's warnings."""
    k = building.get("caregiver_warnings") or {}
    return k.get("offset_for_target") is not None and k["offset_for_target"] > (building["logit_offset"] or 0.0)


def results_markdown(results: dict) -> str:
    pooled, buildings = results["pooled"], results["per_building"]
    lines = [f"# Adapting from one guided walk, on {len(buildings)} unseen buildings", "",
             f"Regenerate: `{results['command']}`", "",
             f"Model: `{results['model_file']}`. Per building: a {results['guided_s']:g} s guided walk (walk seed = seed + "
             f"{results['guided_walk_seed_offset']}), adapted on its clear walking only (every stretch with something within "
             f"the horizon excluded, ±{results['exclude_pad_s']:g} s; the speed rule as for any recorded walk; a walk "
             f"refused for too little clear walking is walked again, once, {_times(results['guided_retry_factor'])} as long "
             f"(at most {MAX_GUIDED_S:g} s) from the same start, as a caregiver told of the refusal would), {results['steps']} fine-tuning steps, the output "
             "calibrated on the excluded stretches before the held-out part (logit x a + b) and shifted for the false-alarm target on the held-out part, but never so far that an "
             "excluded stretch of the guided walk that the model warned of goes unwarned; then the building's "
             f"benchmark walk ({results['seconds']:g} s, "
             f"another route, the one `walkaid evaluate warnings` scores) at camera height {results['camera_height_m']:g} m, "
             "before and after. The floors and the ceiling go through the same hysteresis and scheduler.", "",
             "| row | hazards | warned in time | walls warned | clear min | false alarms /10 min | clear time UNSAFE | balanced acc. |",
             "|---|---|---|---|---|---|---|---|"]
    for row in ROWS:
        r = pooled[row]
        lines.append(f"| {TITLES[row]} | {r['hazards_scored']} | {_pct(r['warned_fraction'])} | {_pct(r['walls_warned_fraction'])} | "
                     f"{r['clear_walking_min']:.1f} | {_num(r['false_alarms_per_10min'])} | {_pct(r['clear_time_unsafe_fraction'])} | "
                     f"{_num(r['per_frame']['balanced_accuracy'])} |")
    lines += ["", kept_line(buildings), "", "## Per building", "",
              "Beside each building's figures, in brackets: the oracle (truth as p) for hazards warned, always UNSAFE for "
              "false alarms and clear time UNSAFE (never UNSAFE warns of none and raises none); of the guided walk's "
              "excluded stretches, always UNSAFE warns of all and never UNSAFE of none.", "",
              "| seed | guided walk s | frames learnt | output calibration | guided walk: excluded stretches warned | logit offset "
              "| hazards | warned before → after (oracle) "
              "| false alarms /10 min before → after (always UNSAFE) | clear time UNSAFE before → after (always UNSAFE) "
              "| kept warnings |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for b in buildings:
        k = b.get("caregiver_warnings") or {}
        offset = "refused" if b["refused"] else f"{b['logit_offset']:+.2f}" + (
            f" (target: {k['offset_for_target']:+.2f})" if bounded(b) else "")
        stretches = f"{k['warned']} of {k['stretches']}" if "stretches" in k else "–"
        lines.append(f"| {b['seed']} | {b['guided_s']:g} | {b['train_frames']} | {_calibration(b.get('output_calibration'))} | {stretches} | {offset} | "
                     f"{b['before']['hazards_scored']} | "
                     f"{b['before']['hazards_warned']} → {b['after']['hazards_warned']} ({b['oracle']['hazards_warned']}) | "
                     f"{_num(b['before']['false_alarms_per_10min'])} → {_num(b['after']['false_alarms_per_10min'])} "
                     f"({_num(b['always_unsafe']['false_alarms_per_10min'])}) | "
                     f"{_pct(b['before']['clear_time_unsafe_fraction'])} → {_pct(b['after']['clear_time_unsafe_fraction'])} "
                     f"({_pct(b['always_unsafe']['clear_time_unsafe_fraction'])}) | "
                     f"{'refused' if b['refused'] else 'yes' if kept_warnings(b) else 'no'} |")
    skipped = [b for b in buildings if (b.get("output_calibration") or {}).get("skipped")]
    if skipped:
        lines += ["", "Output not calibrated:"] + [f"- {b['seed']}: {b['output_calibration']['skipped']}" for b in skipped]
    again = [b for b in buildings if b["refused_walks"] and not b["refused"]]
    if again:
        lines += ["", "Walked again (adapted on the longer walk):"] + [
            f"- {b['seed']}: " + "; ".join(f"the {r['guided_s']:g} s walk was refused: {r['refused']}" for r in b["refused_walks"])
            for b in again]
    refused = [b for b in buildings if b["refused"]]
    if refused:
        lines += ["", "Refused (scored as before):"] + [f"- {b['seed']}: {b['refused']}" for b in refused]
    capped = [b for b in buildings if bounded(b)]
    if capped:
        lines += ["", "Shift bounded to keep the guided walk's warnings (the held-out part's false-alarm target missed): "
                  + ", ".join(str(b["seed"]) for b in capped)]
    return "\n".join(lines) + "\n"


__all__ = ["run_adapt_benchmark", "caregiver_excludes", "guided_walk", "kept_warnings", "results_markdown"]
