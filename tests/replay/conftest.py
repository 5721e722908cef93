"""Fixtures: a few seconds of simulated walk (the tiny model is in tests/conftest.py; scripted walks in helpers.py)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def sim_walk(tmp_path_factory) -> Path:
    """Six seconds of the simulator at 48 px (mp4, with truth.csv)."""
    from walkaid.data.sim.simulate import SimSettings, simulate_walk

    return simulate_walk(tmp_path_factory.mktemp("sim") / "walk", seed=2, settings=SimSettings(seconds=6.0, size_px=48))
