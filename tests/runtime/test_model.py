"""load_model: the exported TorchScript interface, and one clear line for every unusable file."""

import json

import pytest
import torch

from walkaid.errors import UserError
from walkaid.modelfile import FORMAT, META_NAME
from walkaid.runtime.model import load_model

from .stub_model import StubGONetT, write_stub_model


def test_loads_the_interface_and_steps_with_explicit_state(stub):
    model = load_model(stub)
    assert (model.input_size, model.channels) == (32, 3)
    x = torch.rand(1, 3, 32, 32) * 2 - 1
    state = model.initial_state()
    p1, state1, energies = model.step(x, state)
    p2, _, _ = model.step(x, state1)
    assert 0.0 <= p1 <= 1.0 and len(energies) == 3 and all(e >= 0 for e in energies)
    assert p1 != p2  # the state carries over between steps
    assert p1 == model.step(x, model.initial_state())[0]  # and only the state does
    assert model.last_generated.shape == (1, 3, 32, 32)


def test_scripted_matches_eager(stub):
    torch.manual_seed(0)
    eager = StubGONetT(3).eval()
    model = load_model(stub)
    model.module.load_state_dict(eager.state_dict())
    x = torch.rand(1, 3, 32, 32) * 2 - 1
    with torch.no_grad():
        expected = eager.step(x, *eager.initial_state())
    p, _, energies = model.step(x, model.initial_state())
    assert p == pytest.approx(float(expected[0]), abs=1e-6)
    assert energies == pytest.approx(expected[3].reshape(-1).tolist(), abs=1e-6)


def one_line_error(path):
    with pytest.raises(UserError) as info:
        load_model(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    return message


def test_missing_file_is_one_line(tmp_path):
    assert "walkaid export" in one_line_error(tmp_path / "nope.pt")


def test_a_device_or_pipe_is_named_no_regular_file_not_a_missing_one(tmp_path):
    """Found by a walk-through: --model /dev/zero said "no such model file"."""
    import os

    os.mkfifo(tmp_path / "pipe.pt")
    assert "not a regular file" in one_line_error(tmp_path / "pipe.pt")


def test_a_folder_is_named_as_given_with_how_to_make_a_model_of_a_run(tmp_path):
    """Found by a developer walk-through: `--model runs/tiny` said "model.path runs/tiny is a folder", naming a config
    key that was never set."""
    message = one_line_error(tmp_path)
    assert message.startswith(f"{tmp_path}: a folder, not a model file") and "model.path" not in message
    assert "walkaid export RUN --fp32 --out FILE" in message


def test_not_torchscript_is_one_line(tmp_path):
    path = tmp_path / "junk.pt"
    path.write_bytes(b"definitely not a model")
    one_line_error(path)


def test_missing_metadata_is_refused(tmp_path):
    path = tmp_path / "bare.pt"
    with pytest.warns(DeprecationWarning):
        torch.jit.save(torch.jit.script(StubGONetT(3)), str(path))
    assert "walkaid.json" in one_line_error(path)


def test_other_format_is_refused(tmp_path):
    assert "format" in one_line_error(write_stub_model(tmp_path / "odd.pt", input_size=32, format="something-else"))


def test_unsupported_quantization_engine_is_refused(tmp_path):
    assert "no-such-engine" in one_line_error(write_stub_model(tmp_path / "q.pt", input_size=32, quantized_engine="no-such-engine"))


def test_a_model_that_cannot_step_fails_at_load_not_mid_walk(tmp_path):
    # the metadata promises 6 channels, the network takes 3: the smoke step at load catches it
    path = tmp_path / "wrong.pt"
    meta = {"format": FORMAT, "image_size": 32, "channels": 6, "layout": "stereo", "quantized_engine": None}
    with pytest.warns(DeprecationWarning):
        torch.jit.save(torch.jit.script(StubGONetT(3)), str(path), _extra_files={META_NAME: json.dumps(meta)})
    one_line_error(path)
