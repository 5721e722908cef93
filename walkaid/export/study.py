"""``walkaid export-study``: why an int8 export agrees with its float model as well as it does.

Two measurements on the held-out frames export verifies on (``frames.dataset_frames``):

- the int8 recipe, one row per choice: activation range (7 or 8 bits, 8 only where this CPU
  computes it exactly), bias-correction passes (0 or 2) and what is quantized (InvGen, Gen and
  Dis as ``walkaid export`` does, or the discriminator left fp32), each scored like ``walkaid
  export`` (max, p99 and mean |dp|, decisions at 0.5 differing);
- the float model's own sensitivity: p under Gaussian pixel noise of a few grey levels (seeded),
  against p on the clean frames. A model that moves by 0.02 under one grey level of noise
  cannot meet a 0.02 limit through post-training quantization alone.

Prints a Markdown table, or JSON with ``--json``.
"""

from __future__ import annotations

from typing import Any

import torch

from walkaid.export.frames import FrameSet
from walkaid.export.graph import build_step_model
from walkaid.export.quantize import activation_bits, quantize_step_model, quiet_quantization_warnings
from walkaid.export.verify import candidate_outputs, compare, reference_outputs

GREY_LEVEL = 2.0 / 255.0  # one grey level in the network's [-1, 1] input scale


Outputs = tuple[torch.Tensor, torch.Tensor]  # p (N,) and energies (N, 3), as verify computes them


def recipe_rows(nets: dict[str, torch.nn.Module], frames: FrameSet, reference: Outputs, engine: str = "x86") -> list[dict[str, Any]]:
    """One verification per (activation bits, bias-correction passes, Dis int8 or fp32) this CPU can run exactly."""
    quiet_quantization_warnings()
    float_model = build_step_model(nets)
    rows = []
    for float_dis in (False, True):
        for bits in sorted({7, activation_bits(engine)}):
            for passes in (0, 2):
                quantized = quantize_step_model(float_model, frames.calibration, engine, bits, bias_correction_passes=passes,
                                                float_discriminator=float_dis)  # fmt: skip
                result = compare(reference, candidate_outputs(quantized, frames.verification))
                rows.append({"int8": "InvGen, Gen" if float_dis else "InvGen, Gen, Dis", "activation_bits": bits,
                             "bias_correction_passes": passes, **result.as_dict()})  # fmt: skip
    return rows


def noise_rows(nets: dict[str, torch.nn.Module], frames: FrameSet, reference: Outputs, grey_levels: list[float],
               seed: int = 0) -> list[dict[str, Any]]:  # fmt: skip
    """The float model on noisy copies of the frames (sigma in grey levels) against ``reference``, its clean-frame outputs."""
    g = torch.Generator().manual_seed(seed)
    rows = []
    for grey in grey_levels:
        noisy = [[(x + grey * GREY_LEVEL * torch.randn(x.shape, generator=g)).clamp(-1, 1) for x in seq] for seq in frames.verification]
        result = compare(reference, reference_outputs(nets, noisy))
        rows.append({"noise_grey_levels": grey, **result.as_dict()})
    return rows


def no_eight_bit_note(recipe: list[dict[str, Any]]) -> str | None:
    """Why there are no 8-bit rows, when there are none (found by a helper: the help promises them)."""
    if recipe and all(r["activation_bits"] == 7 for r in recipe):
        return ("No 8-bit rows: this CPU's int8 engine cannot run full-range activations exactly (no VNNI), so only "
                "the 7-bit range is studied.")
    return None


def format_markdown(recipe: list[dict[str, Any]], noise: list[dict[str, Any]], source: str) -> str:
    lines = [f"Frames: {source}", "", "| int8 nets | activations | bias correction | max \\|dp\\| | p99 | mean | decisions differing |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in recipe:
        lines.append(f"| {r['int8']} | {r['activation_bits']}-bit | {r['bias_correction_passes']} passes | {r['max_abs_dp']:.3f} | {r['p99_abs_dp']:.3f} "
                     f"| {r['mean_abs_dp']:.4f} | {r['decision_flips']} ({100 * r['flip_fraction']:.2f}%) |")  # fmt: skip
    if no_eight_bit_note(recipe):
        lines += ["", no_eight_bit_note(recipe)]
    lines += ["", "Float model under Gaussian pixel noise (against its clean-frame p):", "",
              "| noise (grey levels, sigma) | max \\|dp\\| | p99 | mean | decisions differing |", "|---|---|---|---|---|"]  # fmt: skip
    for r in noise:
        lines.append(f"| {r['noise_grey_levels']:g} | {r['max_abs_dp']:.3f} | {r['p99_abs_dp']:.3f} | {r['mean_abs_dp']:.4f} "
                     f"| {r['decision_flips']} ({100 * r['flip_fraction']:.2f}%) |")  # fmt: skip
    return "\n".join(lines)
