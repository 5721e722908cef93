"""eager -> scripted -> saved -> loaded give the same outputs; int8 agrees with fp32 (looser)."""

import torch

from walkaid.export.graph import build_step_model
from walkaid.modelfile import load_exported
from walkaid.export.quantize import quantize_step_model
from walkaid.export.verify import candidate_outputs, compare, reference_outputs


def _outputs(module, frames):
    with torch.no_grad():
        h, c = module.initial_state()
        rows = []
        for x in frames:
            p, h, c, energies, generated = module.step(x, h, c)
            rows.append(torch.cat([p, energies.flatten(), generated.flatten()[:64], h.flatten()]))
    return torch.stack(rows)


def test_round_trip_fp32_and_int8(tiny_nets, tiny_frames, tmp_path):
    frames = tiny_frames.verification[0]
    float_model = build_step_model(tiny_nets)
    for name, eager in (("fp32", float_model), ("int8", quantize_step_model(float_model, tiny_frames.calibration))):
        scripted = torch.jit.script(eager)
        path = tmp_path / f"{name}.pt"
        torch.jit.save(scripted, str(path), _extra_files={"walkaid.json": '{"format": "walkaid-model/1", "image_size": 32, "channels": 3}'})
        loaded, _ = load_exported(path)
        expected = _outputs(eager, frames)
        torch.testing.assert_close(_outputs(scripted, frames), expected, atol=1e-6, rtol=0)
        torch.testing.assert_close(_outputs(loaded, frames), expected, atol=1e-6, rtol=0)


def test_int8_agrees_with_fp32_on_a_model_whose_p_varies(tiny_nets, tiny_frames, exported):
    loaded, meta = load_exported(exported["int8"])
    p_ref, e_ref = reference_outputs(tiny_nets, tiny_frames.verification)
    assert p_ref.max() > 0.8 and p_ref.min() < 0.2  # the head tells floor from blocks: p is meaningful
    result = compare((p_ref, e_ref), candidate_outputs(loaded, tiny_frames.verification))
    assert result.max_abs_dp <= 0.02 and result.decision_flips == 0
    assert result.max_abs_dp > 0  # it really is a different (quantized) computation
    assert meta["verification"]["max_abs_dp"] == round(result.max_abs_dp, 6)
