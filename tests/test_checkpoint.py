"""Loading a checkpoint: a file that is not one is one short line saying what it is."""

import pickle
import warnings

import pytest
import torch

from walkaid.checkpoint import load_checkpoint, save_checkpoint
from walkaid.errors import UserError


def _refusal(path) -> str:
    with pytest.raises(UserError) as info:
        load_checkpoint(path)
    return str(info.value)


def test_a_file_that_is_not_a_checkpoint_is_named_in_one_short_line(tmp_path, recwarn):
    (tmp_path / "empty.ckpt").write_bytes(b"")
    (tmp_path / "photo.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    torch.save(torch.nn.Linear(2, 2), tmp_path / "module.pt")  # a whole pickled model: the safe loader refuses it
    with (tmp_path / "objects.pkl").open("wb") as f:
        pickle.dump({"a": {1, 2}}, f, protocol=4)  # torch would warn about the protocol before refusing it
    good = save_checkpoint(tmp_path / "good.ckpt", stage="test", nets={})
    (tmp_path / "cut.ckpt").write_bytes(good.read_bytes()[:200])
    expected = {
        "empty.ckpt": "the file is empty",
        "photo.png": "not a torch file (a checkpoint is the .ckpt that `walkaid train` writes)",
        "module.pt": "a pickle that the safe loader refuses (it takes only tensors and plain values)",
        "objects.pkl": "a pickle that the safe loader refuses",
        "cut.ckpt": "truncated or damaged",
    }
    for name, reason in expected.items():
        line = _refusal(tmp_path / name)
        assert line.startswith(f"{tmp_path / name}: not a readable walkaid checkpoint: {reason}"), line
        assert "\n" not in line and "\x1b" not in line and "weights_only" not in line and len(line) < 200 + len(str(tmp_path)), line
    assert not [w for w in recwarn if "pickle protocol" in str(w.message)]
    assert load_checkpoint(good)["stage"] == "test"


def test_a_folder_is_not_called_missing_and_its_checkpoints_are_named(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    assert _refusal(run) == f"{run}: a folder, not a checkpoint file"  # was "no such checkpoint file"
    save_checkpoint(run / "gonet-t.ckpt", stage="test", nets={})
    save_checkpoint(run / "gonet.ckpt", stage="test", nets={})
    assert _refusal(run) == (f"{run}: a folder, not a checkpoint file; it holds gonet-t.ckpt, gonet.ckpt: "
                             f"name one, e.g. {run / 'gonet-t.ckpt'}")
    assert _refusal(tmp_path / "missing.ckpt") == f"{tmp_path / 'missing.ckpt'}: no such checkpoint file"


def test_a_torchscript_file_given_as_a_checkpoint_is_one_line_without_torchs_warning(tmp_path):
    """torch warns that it is dispatching to torch.jit.load before refusing: the refusal alone is printed."""
    import subprocess
    import sys

    torch.jit.save(torch.jit.script(torch.nn.Linear(2, 2)), tmp_path / "model.pt")
    done = subprocess.run([sys.executable, "-c", "import sys; from walkaid.checkpoint import load_checkpoint\n"
                           "from walkaid.errors import UserError\ntry:\n    load_checkpoint(sys.argv[1])\n"
                           "except UserError as e:\n    print(e, file=sys.stderr)", str(tmp_path / "model.pt")],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.stderr.strip().splitlines() == [f"{tmp_path / 'model.pt'}: not a readable walkaid checkpoint: a TorchScript "
                                                "model (torch.jit.save), not tensors (a checkpoint is the .ckpt that "
                                                "`walkaid train` writes)"], done.stderr


def test_only_torchs_pickle_protocol_note_is_silenced_while_loading(tmp_path, monkeypatch):
    from walkaid import checkpoint

    def load(*args, **kwargs):
        warnings.warn("Detected pickle protocol 4 in the checkpoint", UserWarning)
        warnings.warn("something else worth seeing", UserWarning)
        return {"ok": 1}

    monkeypatch.setattr(checkpoint.torch, "load", load)
    with pytest.warns(UserWarning) as seen:
        assert checkpoint.safe_torch_load(tmp_path / "x.pt", "test file", "made by a test") == {"ok": 1}
    assert [str(w.message) for w in seen] == ["something else worth seeing"]


def test_the_checkpoint_module_names_an_exported_model_s_metadata_as_modelfile_does():
    from walkaid.checkpoint import EXPORTED_META_NAME
    from walkaid.modelfile import META_NAME

    assert EXPORTED_META_NAME == META_NAME
