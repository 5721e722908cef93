"""``walkaid bench model FILE``: ms per frame, Hz and peak memory of an exported model, and the fp32 reference.

Each measurement runs in a fresh subprocess (``python -m walkaid.bench.model --worker ...``),
so its peak RSS (``ru_maxrss``) is its own: the fp32 reference never inflates the int8 figure.
The reference is the float GONet+T as trained (``walkaid.nets``: ConvTranspose2d, BatchNorm),
TorchScript (traced), with the exported model's architecture and random weights (speed does not
depend on the weights). A third subprocess measures the imports alone (torch and walkaid, no model), for scale.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from typing import Any

import numpy as np
import torch
from torch import nn

from walkaid.nets import GONetT, GONetTConfig, build_gonet_t, init_dcgan_weights, residual_energies

MIB = 1024.0  # ru_maxrss is in KiB on Linux
# The deployment targets (issue "Deployment model"), defined for GONet+T int8 at 128 px, w = 64, one thread.
TARGETS = {"median_ms": 5.0, "peak_rss_mib": 300.0, "max_abs_dp": 0.02}
TARGET_FILE = {"precision": "int8", "image_size": 128, "width": 64, "threads": 1}


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / MIB


def _time_steps(module, channels: int, size: int, frames: int, warmup: int) -> list[float]:
    g = torch.Generator().manual_seed(0)
    inputs = [torch.rand(1, channels, size, size, generator=g) * 2 - 1 for _ in range(8)]
    times = []
    with torch.no_grad():
        h, c = module.initial_state()
        for i in range(warmup + frames):
            start = time.perf_counter()
            _, h, c, _, _ = module.step(inputs[i % len(inputs)], h, c)
            if i >= warmup:
                times.append(time.perf_counter() - start)
    return times


class _ReferenceStep(nn.Module):
    """The float nets as trained, behind the exported step interface."""

    def __init__(self, model: GONetT):
        super().__init__()
        self.model = model
        self.hidden = model.head.cfg.hidden

    def initial_state(self) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.zeros(1, 1, self.hidden), torch.zeros(1, 1, self.hidden)

    def forward(self, x, h, c):
        features = self.model.extractor(x)
        p, (h, c) = self.model.head.step(features, (h, c))
        return p, h, c, residual_energies(features.residual), features.generated


def reference_module(config: dict[str, Any]):
    """fp32 reference with the exported model's architecture: random weights, traced (TorchScript)."""
    model = build_gonet_t(GONetTConfig(**config))
    model.apply(init_dcgan_weights)
    reference = _ReferenceStep(model.eval()).eval()
    s = model.head.cfg
    x, h = torch.zeros(1, s.channels, s.image_size, s.image_size), torch.zeros(1, 1, s.hidden)
    with torch.no_grad():
        reference.step = torch.jit.trace(reference, (x, h, h.clone()), check_trace=False)
    return reference


def worker(kind: str, model: str, threads: int, frames: int, warmup: int) -> dict[str, Any]:
    """One measurement in this process: 'model' (the exported file), 'reference' (fp32 nets) or 'baseline'."""
    torch.set_num_threads(threads)  # not walkaid.threads: OpenCV's import would count in every row's memory
    if kind == "baseline":
        return {"peak_rss_mib": round(_peak_rss_mib(), 1)}
    from walkaid.modelfile import load_exported, read_metadata

    meta = read_metadata(model)
    start = time.perf_counter()
    module = load_exported(model)[0] if kind == "model" else reference_module(meta["config"])
    load_s = time.perf_counter() - start
    times = _time_steps(module, int(meta["channels"]), int(meta["image_size"]), frames, warmup)
    return {
        "precision": meta["precision"] if kind == "model" else "fp32",
        "engine": meta.get("quantized_engine") if kind == "model" else None,
        "frames": frames,
        **step_figures(times),
        "peak_rss_mib": round(_peak_rss_mib(), 1),
        "load_s": round(load_s, 3),
    }


def step_figures(times_s: list[float]) -> dict[str, float]:
    """Median, p99 (interpolated, as bench live and soak compute theirs), mean in ms, and Hz at the median."""
    ms = np.asarray(times_s, dtype=float) * 1e3
    median = float(np.median(ms))
    return {"median_ms": round(median, 3), "p99_ms": round(float(np.percentile(ms, 99)), 3),
            "mean_ms": round(float(ms.mean()), 3), "hz": round(1e3 / median, 1)}


def _run_worker(kind: str, model: str, threads: int, frames: int, warmup: int) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "walkaid.bench.model", "--worker", kind, model, "--threads", str(threads),
           "--frames", str(frames), "--warmup", str(warmup)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        from walkaid.errors import UserError

        lines = (done.stderr or done.stdout).strip().splitlines()
        raise UserError(f"bench {kind} of {model} failed: {lines[-1] if lines else f'exit {done.returncode}'}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench(model: str, threads: int = 1, frames: int = 500, reference_frames: int | None = 100, warmup: int = 20) -> dict[str, Any]:
    """Measure ``model`` and the fp32 reference, each in its own process. ``reference_frames=0`` skips the reference.

    Returns the results of the ``walkaid bench model`` report (the settings are the arguments)."""
    from walkaid.modelfile import read_metadata

    meta = read_metadata(model)  # a clear error before spawning anything
    result: dict[str, Any] = {
        "image_size": meta["image_size"],
        "width": (meta.get("config") or {}).get("width"),
        "threads": threads,
        "exported": _run_worker("model", model, threads, frames, warmup),
    }
    if reference_frames:
        result["fp32_reference"] = _run_worker("reference", model, threads, reference_frames, min(warmup, 5))
        result["speedup"] = round(result["fp32_reference"]["median_ms"] / result["exported"]["median_ms"], 2)
    result["import_torch_rss_mib"] = _run_worker("baseline", model, threads, 0, 0)["peak_rss_mib"]
    result["verification"] = meta.get("verification")
    result["targets"] = targets(result)
    return result


def targets(result: dict[str, Any]) -> dict[str, Any]:
    """Each deployment target beside what was measured (agreement comes from the file's export verification)."""
    verification = result.get("verification") or {}
    measured = {"median_ms": result["exported"]["median_ms"], "peak_rss_mib": result["exported"]["peak_rss_mib"],
                "max_abs_dp": verification.get("max_abs_dp")}  # fmt: skip
    out: dict[str, Any] = {
        key: {"measured": value, "limit": limit, "met": None if value is None else value <= limit}
        for key, value, limit in ((k, measured[k], v) for k, v in TARGETS.items())
    }
    out["defined_for"] = "GONet+T int8, 128 px, w = 64, 1 thread"
    measured_as = {"precision": result["exported"]["precision"], "image_size": result["image_size"],
                   "width": result["width"], "threads": result.get("threads", 1)}
    out["differs"] = [f"{key.replace('_', ' ')} {measured_as[key]}" for key, value in TARGET_FILE.items() if measured_as[key] != value]
    out["same_size"] = not out["differs"]  # the file and setting the targets are for (the name kept for --json readers)
    return out


def format_table(settings: dict[str, Any], result: dict[str, Any]) -> str:
    rows = [("exported " + result["exported"]["precision"] + (f" ({result['exported']['engine']})" if result["exported"]["engine"] else ""), result["exported"])]
    if "fp32_reference" in result:
        rows.append(("fp32 reference (nets as trained)", result["fp32_reference"]))
    head = f"{settings['model']}: {result['image_size']} px, w = {result['width']}, {settings['threads']} thread(s)"
    lines = [head, f"{'':34} {'frames':>6} {'median ms':>10} {'p99 ms':>8} {'Hz':>7} {'peak RSS MiB':>13}"]
    for name, r in rows:
        lines.append(f"{name:34} {r['frames']:>6} {r['median_ms']:>10.2f} {r['p99_ms']:>8.2f} {r['hz']:>7.1f} {r['peak_rss_mib']:>13.1f}")
    if "speedup" in result:
        lines.append(f"speed-up over fp32: {result['speedup']:.2f}x")
    lines.append(f"(imports alone, no model: {result['import_torch_rss_mib']:.1f} MiB peak RSS; each row measured in its own process)")
    t = result.get("targets")
    if t:
        lines.append(f"targets ({t['defined_for']}{'' if t['same_size'] else '; measured: ' + ', '.join(t['differs'])}):")
        for key, unit in (("median_ms", "ms median"), ("peak_rss_mib", "MiB peak RSS"), ("max_abs_dp", "max |dp| at export")):
            row = t[key]
            verdict = "not recorded" if row["met"] is None else ("met" if row["met"] else "MISSED")
            if row["met"] is not None and not t["same_size"]:  # found by a tester: "met" for a file the target is not about
                verdict = ("under" if row["met"] else "OVER") + " the limit, but the target is for the file and setting above"
            lines.append(f"  {unit:20} {row['measured'] if row['measured'] is not None else '-':>10} <= {row['limit']:<6} {verdict}")
    return "\n".join(lines)


def _main() -> None:  # the subprocess entry point
    parser = argparse.ArgumentParser()
    parser.add_argument("--worker", choices=("model", "reference", "baseline"), required=True)
    parser.add_argument("model")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--warmup", type=int, default=20)
    args = parser.parse_args()
    import warnings

    warnings.filterwarnings("ignore")
    print(json.dumps(worker(args.worker, args.model, args.threads, args.frames, args.warmup)))


if __name__ == "__main__":
    _main()
