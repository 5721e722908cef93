"""A bad model file is one clear line naming the file and the problem, never a traceback."""

import json
import zipfile

import pytest
import torch

from walkaid.errors import UserError
from walkaid.modelfile import META_NAME, load_exported


def test_loads_with_the_metadata_the_runtime_codes_against(exported):
    module, meta = load_exported(exported["int8"], expect_size=32, expect_channels=3)
    for key in ("walkaid_version", "features", "layout", "preprocessing", "thresholds", "data_fingerprint",
                "weights_sha256", "verification"):  # fmt: skip
        assert key in meta
    assert meta["format"] == "walkaid-model/1" and meta["arch"] == "gonet-t"
    assert meta["precision"] == "int8" and meta["quantized_engine"] == "x86"
    assert meta["preprocessing"]["normalisation"] == "rgb/127.5-1"
    h, c = module.initial_state()
    assert h.shape == (1, 1, 32)


def test_loading_sets_the_engine_the_file_needs(exported):
    torch.backends.quantized.engine = "qnnpack"
    try:
        load_exported(exported["int8"])
        assert torch.backends.quantized.engine == "x86"
    finally:
        torch.backends.quantized.engine = "x86"


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match=r"nope\.pt: no such model file"):
        load_exported(tmp_path / "nope.pt")


def test_a_folder_is_named_a_folder(tmp_path):
    with pytest.raises(UserError, match=rf"{tmp_path}: a folder, not a model file"):
        load_exported(tmp_path)


def test_truncated_file(exported, tmp_path):
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(exported["int8"].read_bytes()[:5000])
    with pytest.raises(UserError, match=r"truncated\.pt: not a readable model file"):
        load_exported(bad)


def test_corrupted_bytes(exported, tmp_path):
    data = bytearray(exported["fp32"].read_bytes())
    with zipfile.ZipFile(exported["fp32"]) as archive:
        info = max(archive.infolist(), key=lambda i: i.file_size)  # the largest weight tensor
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra) + 100
    data[start : start + 16] = bytes(16)
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(bytes(data))
    with pytest.raises(UserError, match=r"corrupt\.pt: corrupted model file"):
        load_exported(bad)


def _with_meta(source, target, **changes):
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_STORED) as zout:
        for item in zin.infolist():
            raw = zin.read(item.filename)
            if item.filename.endswith(META_NAME):
                raw = json.dumps({**json.loads(raw), **changes}).encode()
            zout.writestr(item, raw)
    return target


def test_other_format_version(exported, tmp_path):
    bad = _with_meta(exported["fp32"], tmp_path / "old.pt", format="walkaid-model/0", walkaid_version="0.0.1")
    with pytest.raises(UserError, match=r"old\.pt: model format 'walkaid-model/0' \(walkaid 0\.0\.1\); this walkaid reads 'walkaid-model/1'"):
        load_exported(bad)


def test_metadata_without_the_input_size(exported, tmp_path):
    bad = _with_meta(exported["fp32"], tmp_path / "nosize.pt", image_size=None)
    with pytest.raises(UserError, match=r"nosize\.pt: walkaid\.json lacks a valid 'image_size'"):
        load_exported(bad)


@pytest.mark.parametrize("changes, message", [
    ({"thresholds": "nonsense"}, "an invalid 'thresholds' 'nonsense' (a mapping)"),
    ({"thresholds": {"t_enter": 2}}, "an invalid 'thresholds.t_enter' 2 (a probability, 0 to 1)"),
    ({"preprocessing": "x"}, "an invalid 'preprocessing' 'x' (a mapping)"),
    ({"preprocessing": {"view": "x"}}, "an invalid 'preprocessing.view' 'x' (a mapping)"),
    ({"preprocessing": {"view": {"fov_deg": "wide", "pitch_deg": 0}}}, "an invalid 'preprocessing.view.fov_deg' 'wide'"),
    ({"preprocessing": {"fisheye": {"lens": "triple"}}}, "an invalid 'preprocessing.fisheye.lens' 'triple'"),
    ({"layout": "quad"}, "an invalid 'layout' 'quad' (mono or stereo)"),
])
def test_malformed_metadata_the_runtime_reads_is_one_line(exported, tmp_path, changes, message):
    """Found by an audit: each of these was a traceback (ValueError, AttributeError, TypeError) or passed silently."""
    bad = _with_meta(exported["fp32"], tmp_path / "bad.pt", **changes)
    with pytest.raises(UserError, match=r"bad\.pt: walkaid\.json has ") as raised:
        load_exported(bad)
    assert message in str(raised.value) and str(raised.value).endswith("export the model again")


def test_not_a_walkaid_model(tmp_path):
    plain = tmp_path / "plain.pt"
    torch.jit.save(torch.jit.script(torch.nn.Linear(2, 2)), str(plain))
    with pytest.raises(UserError, match="without walkaid.json"):
        load_exported(plain)


@pytest.mark.parametrize("kwargs, message", [({"expect_size": 128}, "image_size is 32 but the config needs 128"),
                                             ({"expect_channels": 6}, "channels is 3 but the config needs 6")])  # fmt: skip
def test_metadata_that_does_not_fit_the_config(exported, kwargs, message):
    with pytest.raises(UserError, match=message):
        load_exported(exported["fp32"], **kwargs)


def test_a_checkpoint_and_a_model_file_each_name_what_they_are_when_mixed_up(tmp_path, tiny_model):
    """A caregiver handed the wrong one of models/gonet-t.{ckpt,fp32.pt} hears which it is."""
    from walkaid.checkpoint import load_checkpoint, save_checkpoint
    from walkaid.runtime.model import load_model

    ckpt = save_checkpoint(tmp_path / "gonet-t.ckpt", stage="test", nets={})
    with pytest.raises(UserError, match="a training checkpoint, not an exported model file"):
        load_model(ckpt)
    with pytest.raises(UserError, match="an exported model file, not a checkpoint"):
        load_checkpoint(tiny_model)

