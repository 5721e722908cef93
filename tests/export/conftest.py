"""Fixtures: the tiny GONet+T of tiny_gonet.py, its test frames, and one int8 + one fp32 export of it."""

from __future__ import annotations

import pytest
import torch
from .tiny_gonet import make_frames, make_tiny_nets

from walkaid.export.frames import FrameSet


@pytest.fixture(scope="session", autouse=True)
def _one_thread():
    torch.set_num_threads(1)  # the machine is shared; the aid runs on one thread too


@pytest.fixture(scope="session")
def tiny_nets() -> dict:
    return make_tiny_nets()


@pytest.fixture(scope="session")
def tiny_frames() -> FrameSet:
    return make_frames()


@pytest.fixture(scope="session")
def exported(tiny_nets, tiny_frames, tmp_path_factory) -> dict:
    """One int8 and one fp32 export of the tiny model, shared by the read-only tests."""
    from walkaid.export.script import export_model

    folder = tmp_path_factory.mktemp("models")
    files = {}
    for precision in ("int8", "fp32"):
        files[precision] = folder / f"tiny.{precision}.pt"
        export_model(tiny_nets, files[precision], tiny_frames, precision=precision)
    return files
