"""Shared test settings: small thread counts keep the suite fast and repeatable on 2 cores."""

import signal
from pathlib import Path

import pytest
import torch

# A suite started in the background by a shell without job control (`nohup make test &`, some CI
# runners) inherits SIGINT ignored, and Python then installs no Ctrl-C handler, in this process or
# in the walkaid processes the tests start. The tests of Ctrl-C need one: give it back.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True)
def _seed_and_threads():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    yield


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    """Every test its own walkaid cache (walks, traces, adapted models): nothing read from or left in
    ~/.cache/walkaid, and no two parallel workers writing the same entry. Subprocesses inherit it."""
    monkeypatch.setenv("WALKAID_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory) -> Path:
    """The exporter's untrained 32 px GONet+T (int8), verified on a handful of frames: fast to make."""
    from walkaid.export.frames import generated_frames
    from walkaid.export.script import export_model
    from walkaid.export.untrained import untrained_nets

    torch.set_num_threads(1)
    nets = untrained_nets(image_size=32, width=8, seed=0)
    path = tmp_path_factory.mktemp("model") / "tiny.int8.pt"
    export_model(nets, path, generated_frames(nets["gen"], calibration=4, verification=4), precision="int8",
                 meta={"untrained": True})
    return path
