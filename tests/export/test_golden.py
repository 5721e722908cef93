"""Golden outputs of the seeded tiny model catch silent numeric drift (refresh: WALKAID_REFRESH_EXPECT=1)."""

import json
import os
from pathlib import Path

import pytest
import torch

from walkaid.export.graph import build_step_model
from walkaid.modelfile import full_range_exact, load_exported
from walkaid.export.quantize import quantize_step_model

EXPECT = Path(__file__).resolve().parents[1] / "expect" / "export_tiny.json"
TOLERANCE = {"fp32": 1e-5, "int8": 2e-3}


def _key(kind: str) -> str:
    """int8 kernels round differently with and without VNNI, and without VNNI differently again on
    an AVX2-only CPU (an AMD EPYC) than on the Intel Xeon that made the 'no-vnni' record (taken to
    be AVX-512, the CPU capability torch reports there). With VNNI, an AMD EPYC without AMX rounds
    differently from the CPU that made the 'vnni' record (taken to have AMX, the one other path
    its int8 kernels can take). One golden record per kernel family."""
    if kind == "fp32":
        return kind
    if full_range_exact("x86"):
        return f"{kind}@vnni" if torch.cpu._is_amx_tile_supported() else f"{kind}@vnni-no-amx"
    capability = torch.backends.cpu.get_cpu_capability()  # "AVX512", "AVX2", "DEFAULT"...
    return f"{kind}@no-vnni" if capability == "AVX512" else f"{kind}@no-vnni-{capability.lower()}"


def _figures(module) -> dict:
    g = torch.Generator().manual_seed(1234)
    frames = [torch.rand(1, 3, 32, 32, generator=g) * 2 - 1 for _ in range(3)]
    rows = {"p": [], "energies": [], "generated_mean": [], "h_sum": []}
    with torch.no_grad():
        h, c = module.initial_state()
        for x in frames:
            p, h, c, energies, generated = module.step(x, h, c)
            rows["p"].append(round(float(p), 6))
            rows["energies"].append([round(float(e), 6) for e in energies[0]])
            rows["generated_mean"].append(round(float(generated.mean()), 6))
            rows["h_sum"].append(round(float(h.sum()), 6))
    return rows


def _flat(rows: dict) -> torch.Tensor:
    return torch.tensor([v for key in sorted(rows) for item in rows[key] for v in (item if isinstance(item, list) else [item])])


def _module(kind: str, exported: dict, tiny_nets, tiny_frames):
    """fp32 and int8-8bit: the exported files; int8-7bit: the 7-bit quantization (what CPUs without VNNI get)."""
    if kind == "int8-7bit":
        return torch.jit.script(quantize_step_model(build_step_model(tiny_nets), tiny_frames.calibration, bits=7))
    if kind == "int8-8bit" and not full_range_exact("x86"):
        pytest.skip("this CPU's x86 engine cannot run full-range int8 activations (no VNNI)")
    module, meta = load_exported(exported["fp32" if kind == "fp32" else "int8"])
    assert kind == "fp32" or meta["quantization"]["activation_bits"] == 8
    return module


@pytest.mark.parametrize("kind", ["fp32", "int8-8bit", "int8-7bit"])
def test_golden_outputs(exported, tiny_nets, tiny_frames, kind):
    got = _figures(_module(kind, exported, tiny_nets, tiny_frames))
    key = _key(kind)
    if os.environ.get("WALKAID_REFRESH_EXPECT") == "1":
        stored = json.loads(EXPECT.read_text()) if EXPECT.is_file() else {}
        stored[key] = got
        EXPECT.parent.mkdir(parents=True, exist_ok=True)
        EXPECT.write_text(json.dumps(stored, indent=1, sort_keys=True) + "\n")
        pytest.skip(f"refreshed {EXPECT.name} [{key}]")
    stored = json.loads(EXPECT.read_text())
    assert key in stored, f"no golden record for {key} (this CPU's kernels): WALKAID_REFRESH_EXPECT=1 on it adds one"
    expected = stored[key]
    torch.testing.assert_close(_flat(got), _flat(expected), atol=TOLERANCE[kind.split("-")[0]], rtol=0)
