"""The int8 recipe: bias correction removes the rounding bias, the 8-bit range is probed and enforced."""

import numpy as np
import pytest
import torch
from .tiny_gonet import synthetic_images, to_frames

from walkaid.errors import UserError
from walkaid import modelfile
from walkaid.export.graph import build_step_model
from walkaid.modelfile import full_range_exact, load_exported
from walkaid.export.quantize import _head_inputs, activation_bits, correct_biases, quantize_step_model


def _feature_errors(float_model, quantized, frames: torch.Tensor) -> tuple[float, float]:
    """(rms of the per-feature mean error, rms error) of phi_D and phi_F over ``frames``."""
    with torch.no_grad():
        ref, got = float_model.features(frames), quantized.features(frames)
    errors = torch.cat([(g - r).flatten(1) for r, g in zip(ref[1:3], got[1:3])], 1)  # (N, features)
    return float(errors.mean(0).pow(2).mean().sqrt()), float(errors.pow(2).mean().sqrt())


def _head_input_bias(float_model, quantized, frames: torch.Tensor) -> float:
    """Mean |mean error| of what the head's reduce Linears output, over ``frames``."""
    error = _head_inputs(quantized, frames) - _head_inputs(float_model, frames)
    return float(error.mean(0).abs().mean())


def _synthetic(seed: int) -> torch.Tensor:
    return to_frames(np.concatenate([synthetic_images(48, False, seed), synthetic_images(48, True, seed + 1)]))


def test_bias_correction_removes_a_systematic_error_on_held_out_frames(tiny_nets):
    float_model = build_step_model(tiny_nets)
    calibration, held_out = _synthetic(40), _synthetic(42)
    quantized = quantize_step_model(float_model, list(calibration.split(1)), bias_correction_passes=0)
    before = _head_input_bias(float_model, quantized, held_out)
    conv = quantized.dis_down[2]  # an int8 layer in the middle of the discriminator: bias it as rounding would
    conv.set_weight_bias(conv.weight(), conv.bias() + 0.3)
    biased = _head_input_bias(float_model, quantized, held_out)
    assert biased > 5 * before
    correct_biases(float_model, quantized, calibration)
    corrected = _head_input_bias(float_model, quantized, held_out)
    assert corrected < 1.5 * before


def test_a_float_discriminator_stays_exact_while_the_generator_is_quantized(tiny_nets, tiny_frames):
    float_model = build_step_model(tiny_nets)
    held_out = torch.cat([x for seq in tiny_frames.verification for x in seq])
    mixed = quantize_step_model(float_model, tiny_frames.calibration, float_discriminator=True)
    assert all(type(m) in (torch.nn.Conv2d, torch.nn.LeakyReLU) for m in mixed.dis_down)
    assert any(hasattr(m, "set_weight_bias") for m in mixed.invgen_down.modules())  # InvGen is int8
    with torch.no_grad():
        ref, got = float_model.features(held_out), mixed.features(held_out)
        # The discriminator itself is float: fed the int8 I', it gives the float Dis's features of that I'.
        f_of_generated = float_model.dis_down(torch.cat([held_out, got[3]], 0))
    assert not torch.allclose(got[3], ref[3])  # I' comes from int8 InvGen and Gen
    assert torch.allclose(got[2], ref[2], atol=1e-5)  # phi_F of the real frame: float all the way
    assert torch.allclose(got[1], (f_of_generated[: len(held_out)] - f_of_generated[len(held_out) :]).abs(), atol=1e-5)


def test_bias_correction_leaves_the_float_model_alone(tiny_nets, tiny_frames):
    float_model = build_step_model(tiny_nets)
    before = {k: v.clone() for k, v in float_model.state_dict().items()}
    quantize_step_model(float_model, tiny_frames.calibration)
    assert all(torch.equal(before[k], v) for k, v in float_model.state_dict().items())


@pytest.mark.skipif(not full_range_exact("x86"), reason="this CPU's x86 engine saturates full-range activations (no VNNI)")
def test_the_full_8_bit_range_halves_the_feature_error_where_it_is_exact(tiny_nets, tiny_frames):
    float_model = build_step_model(tiny_nets)
    held_out = torch.cat([x for seq in tiny_frames.verification for x in seq])
    errors = {bits: _feature_errors(float_model, quantize_step_model(float_model, tiny_frames.calibration, bits=bits), held_out)[1]
              for bits in (7, 8)}  # fmt: skip
    assert errors[8] < 0.75 * errors[7]
    assert activation_bits("x86") == 8


def test_an_8_bit_file_is_refused_where_the_engine_would_saturate(exported, monkeypatch):
    module, meta = load_exported(exported["int8"])
    if meta["quantization"]["activation_bits"] != 8:
        pytest.skip("this CPU exported with the 7-bit range")
    monkeypatch.setattr(modelfile, "full_range_exact", lambda engine: False)
    with pytest.raises(UserError, match=r"tiny\.int8\.pt: int8 model with full-range activations.*no VNNI.*fp32 model"):
        load_exported(exported["int8"])


def test_the_probe_answers_no_for_an_engine_this_torch_lacks():
    assert full_range_exact("no-such-engine") is False
