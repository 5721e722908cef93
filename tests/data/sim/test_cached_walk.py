"""cached_walk: the one way the benchmarks and the demo keep simulated walks (complete walks or nothing)."""

import pytest

from walkaid.data.sim import simulate as sim
from walkaid.data.sim.simulate import SimSettings, cached_walk

TINY = SimSettings(seconds=1.0, size_px=32)


def test_a_walk_is_simulated_once_then_read_from_the_cache(tmp_path, monkeypatch):
    path = cached_walk(tmp_path / "cache" / "w1", seed=1, settings=TINY)
    assert (path / "walk.yaml").is_file() and path == tmp_path / "cache" / "w1"
    monkeypatch.setattr(sim, "simulate_walk", lambda *a, **k: pytest.fail("simulated again"))
    assert cached_walk(path, seed=1, settings=TINY) == path
    assert [p.name for p in path.parent.iterdir()] == ["w1"]  # no hidden work folder left


def test_a_stopped_simulation_leaves_nothing_in_the_cache(tmp_path, monkeypatch):
    def stopped(out_dir, *args, **kwargs):
        out_dir.mkdir()
        (out_dir / "video.mp4").write_bytes(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(sim, "simulate_walk", stopped)
    with pytest.raises(KeyboardInterrupt):
        cached_walk(tmp_path / "cache" / "w1", seed=1, settings=TINY)
    assert list((tmp_path / "cache").iterdir()) == []


def test_a_walk_another_process_finished_first_is_kept(tmp_path, monkeypatch):
    target = tmp_path / "cache" / "w1"
    real = sim.simulate_walk

    def racing(out_dir, *args, **kwargs):
        real(out_dir, *args, **kwargs)
        target.mkdir()  # the other process's complete walk lands first
        (target / "walk.yaml").write_text("theirs\n")
        (target / "video.mp4").write_bytes(b"theirs")

    monkeypatch.setattr(sim, "simulate_walk", racing)
    assert cached_walk(target, seed=1, settings=TINY) == target
    assert (target / "walk.yaml").read_text() == "theirs\n"


def test_work_a_killed_simulation_left_is_removed_and_another_runs_is_kept(tmp_path):
    """Found by an interruption audit: SIGKILL skips the clean-up, and the hidden work folders piled up in the cache."""
    import os
    import time

    cache = tmp_path / "cache"
    killed, running, other = cache / ".w1-killed", cache / ".w1-running", cache / ".w2-killed"
    for work in (killed, running, other):
        (work / "walk").mkdir(parents=True)
        (work / "walk" / "video.mp4").write_bytes(b"half")
    old = time.time() - sim.STALE_WORK_S - 60
    for work in (killed, other):
        for item in (work / "walk" / "video.mp4", work / "walk", work):
            os.utime(item, (old, old))
    cached_walk(cache / "w1", seed=1, settings=TINY)
    assert sorted(p.name for p in cache.iterdir()) == [".w1-running", ".w2-killed", "w1"]  # another walk's is its own
