"""Fixtures for the runtime tests: a saved stub model (``stub_model.py``) with the exported interface."""

import pytest

from .stub_model import write_stub_model


@pytest.fixture(scope="session")
def stub(tmp_path_factory):
    """A 32 px stub model file: the real loading path in a second (not a trained network)."""
    return write_stub_model(tmp_path_factory.mktemp("model") / "stub.pt", input_size=32)
