"""``walkaid evaluate warnings``: does the aid warn in time on buildings it never saw?

One simulated walk per seed (the wearer walker, cached), each replayed through the same loop as
``walkaid run`` with the model; then the same loop again with three reference probabilities in
the model's place, through the same hysteresis and scheduler:

- ``oracle``: the simulator's truth as p (1 when the corridor is free to the horizon, else 0),
  the ceiling any model can reach under these definitions;
- ``always_unsafe`` (p = 0) and ``never_unsafe`` (p = 1), the two floors.

Every row is scored with :mod:`walkaid.replay.metrics`, pooled over the walks and per building
and per hazard type, into ``results.json``, ``results.md`` and ``results.png``. The walks run one
process per core.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from walkaid.errors import UserError
from walkaid.jsonsafe import json_safe
from walkaid.outdir import atomic_file, atomic_write_text
from walkaid.replay.metrics import FEW_CLEAR_MIN, MISSED_BECAUSE, REFERENCES, Definitions, blocked_bands
from walkaid.runtime.signals import map_in_workers

log = logging.getLogger(__name__)

ROW_TITLES = {"model": "model", **REFERENCES}  # the ceiling and the floors, named as replay and tune name them
ROWS = tuple(ROW_TITLES)
KEYS = ("hazards_scored", "hazards_warned", "warned_fraction", "lead_s_median", "walls_scored", "walls_warned_fraction",
        "clear_walking_min", "false_alarms_per_10min", "clear_time_unsafe_fraction")
FORMAT = "walkaid-warnings/1"  # results.json's format, by which `evaluate --out` knows this suite's folder
MAX_SEEDS = 200


@dataclass(frozen=True)
class WalkSpec:
    """One benchmark walk: the seed (building and walk), its length and the camera height."""

    seed: int
    duration_s: float  # the walk's length
    camera_height_m: float


def parse_seeds(text: str) -> list[int]:
    """``"A-B"`` (inclusive) or ``"A,B,C"`` -> seeds; one clear line for anything else."""
    if "," in text and any(not v.strip() for v in text.split(",")):
        raise UserError(f"--seeds {text!r}: an empty item in the list (give A-B or seeds separated by single commas)")
    try:
        if "-" in text.strip().lstrip("-"):
            a, b = (int(v) for v in text.split("-", 1))
            seeds = list(range(a, b + 1)) if b - a < MAX_SEEDS else []  # a range too long is refused before it is built
        else:
            seeds = [int(v) for v in text.split(",")]
    except ValueError:
        seeds = []
    if not seeds or any(s < 0 for s in seeds) or len(seeds) > MAX_SEEDS:
        raise UserError(f"--seeds must be A-B (A <= B) or a comma-separated list of 1 to {MAX_SEEDS} seeds >= 0, got {text!r}")
    if len(set(seeds)) < len(seeds):  # a building counted twice in the pooled rows, once per building
        twice = sorted({s for s in seeds if seeds.count(s) > 1})
        raise UserError(f"--seeds {text!r}: {', '.join(map(str, twice))} given more than once (each building is scored once)")
    return seeds


def seeds_text(seeds: list[int]) -> str:
    """``[1, 2, 3]`` -> ``"1-3"``; a list with gaps is written out: ``"1,6,7"``."""
    if len(seeds) > 1 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(str(s) for s in seeds)


def walk_path(spec: WalkSpec) -> Path:
    """The cached walk of ``spec``, simulated now if it is not there yet."""
    from walkaid.data.sim import SIM_VERSION
    from walkaid.data.sim.simulate import SimSettings, cached_walk
    from walkaid.resources import cache_dir

    path = cache_dir() / "warnings" / f"wearer-{spec.seed}-{spec.duration_s:g}s-{spec.camera_height_m:g}m-{SIM_VERSION}"
    return cached_walk(path, spec.seed, SimSettings(seconds=spec.duration_s, camera_height_m=spec.camera_height_m))


def score_walk(job: tuple[WalkSpec, str, str | None]) -> dict:
    """Simulate (or reuse) one walk, replay it with the model, score all four rows (runs in a worker)."""
    from walkaid.config import load_config
    from walkaid.data.walk import open_walk
    from walkaid.replay.metrics import definitions_for, evaluate
    from walkaid.replay.recorded import recorded_parts, reference_rows, simulate_ticks
    from walkaid.replay.tune import record_trace
    from walkaid.runtime.model import load_model
    from walkaid.threads import use_threads

    use_threads(1)
    spec, model_path, config_path = job
    config = load_config(config_path)
    config.model.path = model_path
    path = walk_path(spec)
    walk = open_walk(path)
    model = load_model(model_path, threads=1)
    trace = record_trace(path, config, model, model_path)
    parts = recorded_parts(config)
    settings = parts["hysteresis"].settings
    result = {"seed": spec.seed, "building": walk.meta.building, "walk": str(path), "model_file": model_path}
    # Every row sees the frames the model's loop saw, at the ticks it saw them.
    result["model"] = evaluate(truth=walk.truth, definitions=definitions_for(settings.dwell_exit_s, config.rate.inference_hz),
                               **simulate_ticks(trace, config, settings, parts))
    return {**result, **reference_rows(trace, config, settings, parts)}


def _cell(value, key: str) -> str:
    if value is None:
        return "–"
    if key.endswith("fraction"):
        return f"{100 * value:.1f}%"
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def results_markdown(results: dict) -> str:
    """The tables of results.md: the four rows pooled, per hazard type, per building."""
    heads = ["row", "hazards", "warned in time", "median lead s", "walls", "walls warned", "clear min", "false alarms /10 min",
             "clear time UNSAFE", "balanced acc."]
    n = len(results["seeds"])
    lines = [f"# Warnings in time on {n} building{'s' if n != 1 else ''}", "",
             f"Regenerate: `{results['command']}`", "",
             f"Model: `{results['model_file']}`; hysteresis {results['hysteresis']}; walks of {results['seconds']:g} s "
             f"at camera height {results['camera_height_m']:g} m, seeds {seeds_text(results['seeds'])}; "
             f"horizon {results['definitions']['horizon_m']:g} m (definitions: walkaid/replay/metrics.py).", "",
             "| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for row in ROWS:
        r = results[row]
        cells = [ROW_TITLES[row], str(r["hazards_scored"]), _cell(r["warned_fraction"], "warned_fraction"),
                 _cell(r["lead_s_median"], ""), str(r["walls_scored"]), _cell(r["walls_warned_fraction"], "walls_warned_fraction"),
                 f"{r['clear_walking_min']:.1f}", _cell(r["false_alarms_per_10min"], ""),
                 _cell(r["clear_time_unsafe_fraction"], "clear_time_unsafe_fraction"),
                 _cell(r["per_frame"]["balanced_accuracy"], "")]
        lines.append("| " + " | ".join(cells) + " |")
    clear_min = results["model"]["clear_walking_min"]
    if clear_min < FEW_CLEAR_MIN:
        lines += ["", f"Only {clear_min:.1f} min of clear walking in all" + (
            f": one false alarm is {10 / clear_min:.1f} per 10 min, so these rates say little" if clear_min > 0 else
            ": no false-alarm rate") + f". Score at least {FEW_CLEAR_MIN:g} min (longer walks or more seeds)."]
    lines += ["", "## Why hazards were missed (walls apart; definitions: walkaid/replay/metrics.py)", "",
              "unseen: p never fell below 0.5 before the 1 m line; late: it first fell after the check (1.5 s before "
              "the line); not held: it fell before the check, yet the state was not UNSAFE then.", "",
              "| row | missed | unseen | late | not held |", "|---|---|---|---|---|"]
    for row in ROWS:
        r, why = results[row], results[row].get("missed_because", {})
        lines.append(f"| {ROW_TITLES[row]} | {r['hazards_missed']} | " + " | ".join(str(why.get(k, 0)) for k in MISSED_BECAUSE) + " |")
    lines += ["", "## Warned in time, per hazard type", "",
              "Blocked frames: the frames with this type in the corridor within the horizon; called blocked: the "
              "model's p < 0.5 there (the oracle and always UNSAFE: all of them; never UNSAFE: none).", "",
              "| type | scored | " + " | ".join(ROW_TITLES[r] for r in ROWS) + " | blocked frames | model: called blocked |",
              "|" + "---|" * (len(ROWS) + 4)]
    for kind in sorted(results["oracle"]["per_type"]):
        entry = results["model"]["per_type"].get(kind, {})
        cells = [kind, str(results["oracle"]["per_type"][kind]["scored"])]
        cells += [_cell(results[r]["per_type"].get(kind, {}).get("warned_fraction"), "warned_fraction") for r in ROWS]
        cells += [str(entry.get("frames", 0)), _cell(entry.get("frames_called_blocked_fraction"), "fraction")]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Where it sees: frames called blocked (p < 0.5), by metres to the nearest obstacle in the corridor", "",
              f"Up to the horizon ({results['definitions']['horizon_m']:g} m) the truth says blocked: the model should "
              "call them blocked; beyond it, not.", "",
              "| distance | truth | frames | " + " | ".join(ROW_TITLES[r] for r in ROWS) + " |", "|" + "---|" * (len(ROWS) + 3)]
    within = blocked_bands(Definitions(**results["definitions"]))
    for k, (band, counts) in enumerate(results["model"].get("per_distance", {}).items()):
        cells = [band, "blocked" if k < within else "not blocked", str(counts["frames"])]
        cells += [_cell(results[r]["per_distance"][band]["called_blocked_fraction"], "fraction") for r in ROWS]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Per building (model / oracle; false alarms and clear time UNSAFE: model / always UNSAFE)", "",
              "Never UNSAFE warns of nothing and raises no false alarm; the oracle raises none and always UNSAFE warns "
              "of every hazard and wall.", "",
              "| seed | building | hazards | warned (model / oracle) | walls warned (model / oracle) | clear min "
              "| false alarms /10 min (model / always UNSAFE) | clear time UNSAFE (model / always UNSAFE) |",
              "|---|---|---|---|---|---|---|---|"]
    for seed, b in results["per_building"].items():
        m, o, a = b["model"], b["oracle"], b["always_unsafe"]
        lines.append(f"| {seed} | {b['building']} | {m['hazards_scored']} | {_cell(m['warned_fraction'], 'warned_fraction')} / "
                     f"{_cell(o['warned_fraction'], 'warned_fraction')} | {_cell(m['walls_warned_fraction'], 'walls_warned_fraction')} / "
                     f"{_cell(o['walls_warned_fraction'], 'walls_warned_fraction')} | "
                     f"{m['clear_walking_min']:.1f} | {_cell(m['false_alarms_per_10min'], '')} / {_cell(a['false_alarms_per_10min'], '')} | "
                     f"{_cell(m['clear_time_unsafe_fraction'], 'clear_time_unsafe_fraction')} / "
                     f"{_cell(a['clear_time_unsafe_fraction'], 'clear_time_unsafe_fraction')} |")
    return "\n".join(lines) + "\n"


def plot_results(path: Path, results: dict) -> Path:
    """Per building: share of hazards warned in time and false alarms per 10 min, the model beside the oracle
    and always UNSAFE (never UNSAFE: no warning, no false alarm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = list(results["per_building"])
    x = np.arange(len(seeds))
    fig, (a, b) = plt.subplots(2, 1, figsize=(max(6, 0.6 * len(seeds) + 2), 5.5), dpi=100, sharex=True)
    for offset, row, colour in ((-0.27, "model", "tab:blue"), (0.0, "oracle", "tab:green"), (0.27, "always_unsafe", "0.6")):
        warned = [results["per_building"][s][row]["warned_fraction"] for s in seeds]
        false = [results["per_building"][s][row]["false_alarms_per_10min"] for s in seeds]
        a.bar(x + offset, [np.nan if v is None else 100 * v for v in warned], 0.27, color=colour, label=ROW_TITLES[row])
        b.bar(x + offset, [np.nan if v is None else v for v in false], 0.27, color=colour)
    a.set_ylabel("hazards warned in time (%)")
    a.set_ylim(0, 105)
    a.legend(fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3, frameon=False)  # above: bars reach 100%
    b.set_ylabel("false alarms / 10 min clear")
    b.set_xticks(x, seeds, rotation=45, fontsize=8)
    b.set_xlabel("seed (building)")
    fig.tight_layout()
    with atomic_file(path, suffix=".tmp.png") as tmp:  # matplotlib reads the format from the name's end
        fig.savefig(tmp)
    plt.close(fig)
    return path


def check_walk(duration_s: float, camera_height_m: float) -> None:
    """The benchmark walk's length and camera height, or one line saying what is allowed."""
    if not 10.0 <= duration_s <= 3600.0:
        raise UserError(f"--seconds must be 10 to 3600, got {duration_s:g}")
    if not 0.2 <= camera_height_m <= 2.0:
        raise UserError(f"--camera-height must be 0.2 to 2.0 m, got {camera_height_m:g}")


def run_warnings(model_path: str | None, out_dir: str | Path, *, command: str, seeds: list[int], walk_duration_s: float = 300.0,
                 camera_height_m: float = 1.0, config_path: str | None = None, jobs: int | None = None) -> Path:
    """Run the benchmark and write ``results.json``, ``results.md`` and ``results.png`` in ``out_dir``."""
    from walkaid.config import load_config
    from walkaid.replay.metrics import combine, definitions_for
    from walkaid.runtime.model import load_model, resolve_model_path

    check_walk(walk_duration_s, camera_height_m)
    config = load_config(config_path)  # a bad config or model fails before minutes of simulation
    model_file = str(resolve_model_path(model_path or config.model.path))
    load_model(model_file, threads=1)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(seeds)))
    specs = [WalkSpec(seed, walk_duration_s, camera_height_m) for seed in seeds]
    work = [(spec, model_file, config_path) for spec in specs]
    per_walk = map_in_workers(score_walk, work, jobs, desc="evaluate warnings", unit="walk")
    from walkaid.runtime.hysteresis import HysteresisSettings

    results = {
        "format": FORMAT, "command": command, "model_file": model_file, "seeds": seeds, "seconds": walk_duration_s,
        "camera_height_m": camera_height_m, "hysteresis": asdict(HysteresisSettings.from_config(config.hysteresis)),
        "definitions": asdict(definitions_for(config.hysteresis.resolved()["dwell_exit_s"], config.rate.inference_hz)),
        **{row: combine([w[row] for w in per_walk]) for row in ROWS},
        "per_building": {str(w["seed"]): {"building": w["building"], **{row: {k: w[row][k] for k in KEYS + ("per_type",)}
                                                                         for row in ROWS}} for w in per_walk},
        "encounters": {str(w["seed"]): w["model"]["encounters"] for w in per_walk},
    }
    results = json_safe(results, digits=4)
    out.mkdir(parents=True, exist_ok=True)
    plot_results(out / "results.png", results)  # results.json last: a folder holding it holds the whole set
    atomic_write_text(out / "results.md", results_markdown(results))
    atomic_write_text(out / "results.json", json.dumps(results, indent=1) + "\n")
    print(results_markdown(results).split("\n## ")[0])
    return out / "results.md"


__all__ = ["run_warnings", "parse_seeds", "seeds_text", "results_markdown", "walk_path", "WalkSpec", "ROWS"]
