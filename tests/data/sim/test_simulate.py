import numpy as np
import pytest

from walkaid.cli import main
from walkaid.data.sim.render import RenderSettings
from walkaid.data.sim.simulate import SimSettings, render_walk, simulate_walk
from walkaid.data.walk import open_walk

SMALL = SimSettings(seconds=4.0, fps=3.0, size_px=64)


def test_same_seed_same_frames_and_labels_different_seed_different():
    a = list(render_walk(11, SMALL))
    b = list(render_walk(11, SMALL))
    c = list(render_walk(12, SMALL))
    assert len(a) == 12
    assert all(np.array_equal(x.image_bgr, y.image_bgr) for x, y in zip(a, b))
    assert [x.truth for x in a] == [y.truth for y in b]
    assert any(not np.array_equal(x.image_bgr, y.image_bgr) for x, y in zip(a, c))


def test_simulated_walk_is_a_valid_walk_with_truth(tmp_path):
    out = simulate_walk(tmp_path / "walk", 3, SimSettings(seconds=3.0, fps=3.0, size_px=64, depth=True, video="png"))
    walk = open_walk(out)
    assert len(walk) == 9 and walk.meta.layout == "mono" and walk.meta.camera.fov_deg == 180.0
    assert walk.truth is not None and set(walk.truth["traversable"]) <= {0, 1}
    assert np.all(np.diff(walk.telemetry["t_s"]) > 0)
    depth = walk.depth()
    assert depth.shape == (9, 64, 64) and depth.dtype == np.float16 and float(depth.max()) > 1.0
    frame = next(walk.frames())
    assert frame.image_bgr.shape == (64, 64, 3)


def test_stereo_frames_are_side_by_side_and_differ(tmp_path):
    """Without render noise the two views differ only by the baseline: the same scene, not the same pixels."""
    quiet = RenderSettings(noise_std=0.0, blur=False)
    frames = list(render_walk(2, SimSettings(seconds=1.0, fps=2.0, size_px=64, stereo=True, render=quiet)))
    image = frames[0].image_bgr
    assert image.shape == (64, 128, 3)
    left, right = image[:, :64].astype(int), image[:, 64:].astype(int)
    assert not np.array_equal(left, right)
    assert np.abs(left - right).mean() < 0.25 * np.abs(left - left.mean()).mean()  # 11.5 cm apart: nearly alike


@pytest.mark.parametrize("argv, words", [
    (["--seconds", "0"], "--seconds"),
    (["--seconds", "-3"], "--seconds"),
    (["--fps", "100"], "--fps"),
    (["--camera-height", "3"], "--camera-height"),
    (["--camera-height", "0.1"], "--camera-height"),
    (["--size", "7"], "--size"),
    (["--stereo", "--depth"], "--depth"),
    (["--horizon", "0"], "--horizon"),
    (["--horizon", "12"], "--horizon"),
    (["--horizon", "0.2"], "--horizon must be 0.5 to 8.0 m, got 0.2"),  # annotate's range too (found by an audit)
    (["--seed", "-1"], "walkaid: error: --seed must be >= 0, got -1"),  # was "... got -1 and None"
    (["--walk-seed", "-5"], "walkaid: error: --walk-seed must be >= 0, got -5"),
])
def test_bad_inputs_are_refused_with_one_line(tmp_path, capsys, argv, words):
    code = main(["simulate", "--out", str(tmp_path / "w"), *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and words in err and len(err.splitlines()) == 1
    assert not (tmp_path / "w").exists()


def test_an_existing_walk_is_never_overwritten(tmp_path, capsys):
    out = tmp_path / "w"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["simulate", "--out", str(out), "--seconds", "1"]) == 2
    assert "not empty" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_an_out_or_contact_sheet_that_cannot_be_written_is_one_line_and_nothing_is_replaced(tmp_path, capsys):
    (tmp_path / "a-file").write_text("kept")
    assert main(["simulate", "--out", str(tmp_path / "a-file" / "w"), "--seconds", "1"]) == 2
    assert "a-file is a file" in capsys.readouterr().err
    sheet = tmp_path / "sheet.png"
    sheet.write_bytes(b"someone's picture")
    assert main(["simulate", "--contact-sheet", str(sheet), "--size", "64"]) == 2
    assert "already exists" in capsys.readouterr().err and sheet.read_bytes() == b"someone's picture"
    # a walk asked for beside it was dropped without a word (found by a tester)
    assert main(["simulate", "--out", str(tmp_path / "w"), "--contact-sheet", str(tmp_path / "s.png")]) == 2
    assert "give --out or --contact-sheet, not both" in capsys.readouterr().err and not (tmp_path / "s.png").exists()


def test_a_contact_sheet_is_written_into_a_new_folder(tmp_path):
    sheet = tmp_path / "new" / "sheet.png"
    assert main(["simulate", "--contact-sheet", str(sheet), "--size", "64"]) == 0
    assert sheet.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_writes_a_short_walk(tmp_path):
    out = tmp_path / "w"
    assert main(["simulate", "--out", str(out), "--seed", "4", "--seconds", "2", "--size", "64", "--stereo"]) == 0
    walk = open_walk(out)
    assert walk.meta.layout == "stereo-sbs" and walk.meta.width_px == 128 and len(walk) == 6


@pytest.mark.parametrize("walker", ["wearer", "sighted"])
def test_both_walkers_write_a_walk_that_says_who_walked(tmp_path, walker):
    out = tmp_path / walker
    assert main(["simulate", "--out", str(out), "--seed", "4", "--seconds", "3", "--size", "48", "--walker", walker]) == 0
    walk = open_walk(out)
    assert walk.meta.source.endswith(f"{walker} walker") and len(walk) == 9
    assert np.isfinite(walk.truth["corridor_distance_m"]).any() or (walk.truth["traversable"] == 1).all()


def test_a_walk_seed_walks_the_same_building_another_way(tmp_path):
    from walkaid.data.sim.generate import generate_building

    a = simulate_walk(tmp_path / "a", 11, SMALL)
    b = simulate_walk(tmp_path / "b", 11, SMALL, walk_seed=500)
    assert open_walk(a).meta.building == open_walk(b).meta.building == generate_building(11, SMALL.building_settings()).name
    speeds = [open_walk(w).telemetry["speed_mps"] for w in (a, b)]
    assert not np.allclose(speeds[0], speeds[1])  # another walk: another pace and route
    assert main(["simulate", "--out", str(tmp_path / "c"), "--seed", "11", "--walk-seed", "-1"]) == 2


def test_a_walk_stopped_early_says_what_it_left(tmp_path, capsys, monkeypatch):
    """Found by a helper: Ctrl-C in the first seconds left a walk folder replay could not open, without a word."""
    from walkaid.data.sim import simulate

    def stopped_after(frames):
        def fake(out_dir, seed, settings, progress=None, walk_seed=None):
            out = tmp_path / out_dir
            out.mkdir(exist_ok=True)
            (out / "walk.yaml").write_text("format: walkaid-walk/1\n")
            for k in range(frames):
                progress(k + 1, 30)
            raise KeyboardInterrupt
        return fake

    monkeypatch.setattr(simulate, "simulate_walk", stopped_after(0))
    assert main(["simulate", "--out", str(tmp_path / "w"), "--seconds", "10"]) == 130
    assert "stopped before any frame was written; " in capsys.readouterr().err and not (tmp_path / "w").exists()
    monkeypatch.setattr(simulate, "simulate_walk", stopped_after(4))
    assert main(["simulate", "--out", str(tmp_path / "v"), "--seconds", "10"]) == 130
    assert f"stopped after 4 of 30 frames: {tmp_path / 'v'} holds them" in capsys.readouterr().err
    assert (tmp_path / "v" / "walk.yaml").exists()
