"""Bad input is one clear line (exit 2); what was written is kept and marked partial."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from walkaid.cli import main
from walkaid.config import WalkaidConfig
from walkaid.errors import UserError
from walkaid.replay.replay import run_replay


@pytest.fixture()
def truncated_video(tmp_path):
    """An MJPG AVI of 30 frames cut in half: it opens, then ends early."""
    path = tmp_path / "full.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 3.0, (48, 48))
    rng = np.random.default_rng(0)
    for _ in range(30):
        writer.write(rng.integers(0, 255, (48, 48, 3), dtype=np.uint8))
    writer.release()
    cut = tmp_path / "cut.avi"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    return cut


def test_a_truncated_video_is_one_clear_error_and_a_partial_summary(truncated_video, tiny_model, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(UserError, match="truncated"):
        run_replay(truncated_video, out, WalkaidConfig(), model_path=str(tiny_model), progress=False)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True and "truncated" in summary["reason"]
    assert 0 < summary["ticks"] < 30
    timeline = (out / "timeline.csv").read_text().splitlines()
    assert len(timeline) == summary["ticks"] + 1  # header + what was replayed, kept
    assert (out / "report.html").exists() and "Partial replay" in (out / "report.html").read_text()


def test_the_cli_says_it_in_one_line(truncated_video, tiny_model, tmp_path, capsys):
    assert main(["replay", str(truncated_video), "--model", str(tiny_model), "--out", str(tmp_path / "o")]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("walkaid: error:")]
    assert len(err) == 1 and "truncated" in err[0]


def test_an_empty_folder_writes_nothing(tmp_path, tiny_model, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["replay", str(empty), "--model", str(tiny_model), "--out", str(tmp_path / "o")]) == 2
    assert "empty folder" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_label_file_that_does_not_match_the_video(sim_walk, tiny_model, tmp_path, capsys):
    import shutil

    walk = tmp_path / "walk"
    shutil.copytree(sim_walk, walk)
    rows = (walk / "truth.csv").read_text().splitlines()
    (walk / "truth.csv").write_text("\n".join(rows[:-3]) + "\n")  # three frames short
    assert main(["replay", str(walk), "--model", str(tiny_model), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "truth.csv" in err and "frames" in err


def test_an_image_folder_replays(tmp_path, tiny_model):
    folder = tmp_path / "images"
    folder.mkdir()
    rng = np.random.default_rng(1)
    for i in range(6):
        cv2.imwrite(str(folder / f"{i:03d}.png"), rng.integers(0, 255, (40, 40, 3), dtype=np.uint8))
    summary = run_replay(folder, tmp_path / "out", WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False)
    assert summary["kind"] == "images" and summary["ticks"] == 6 and summary["metrics"] is None
    # found by an audit: --out the image folder itself (with --force) wrote timeline.png among the frames
    before = sorted(p.name for p in folder.iterdir())
    with pytest.raises(UserError, match="is the input itself"):
        run_replay(folder, folder, WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False, force=True)
    assert sorted(p.name for p in folder.iterdir()) == before
    # and a folder inside it, as a walk's own frames/ inside a walk (found by a walk-through)
    (folder / "sub").mkdir()
    with pytest.raises(UserError, match="lies inside the input"):
        run_replay(folder, folder / "sub", WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False,
                   force=True)
    assert not any((folder / "sub").iterdir())
    # the reverse: the input among the outputs --force would replace (found by a review: the frames were deleted)
    thumbs = tmp_path / "earlier" / "thumbs"
    thumbs.mkdir(parents=True)
    for i in range(3):
        cv2.imwrite(str(thumbs / f"tick-{i:06d}.jpg"), np.zeros((40, 40, 3), np.uint8))
    with pytest.raises(UserError, match="holds the input .* among the files replay writes there \\(its thumbs\\)"):
        run_replay(thumbs, tmp_path / "earlier", WalkaidConfig(), model_path=str(tiny_model), progress=False,
                   video=False, force=True)
    assert len(list(thumbs.glob("tick-*.jpg"))) == 3
    (folder / "sub" / "notes.txt").write_text("mine")  # a folder inside the input, not empty: refused for that, first
    with pytest.raises(UserError, match="lies inside the input"):
        run_replay(folder, folder / "sub", WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False)


def test_a_hazards_file_in_an_image_folder_is_refused_not_ignored(tmp_path, tiny_model, capsys):
    """Found by an audit: replay scored nothing, tune said there was no hazards.csv, and adapt learnt the
    hazard it names as clear floor (tests/train/test_adapt.py): an image folder's frames have no recorded times."""
    folder = tmp_path / "images"
    folder.mkdir()
    rng = np.random.default_rng(1)
    for i in range(6):
        cv2.imwrite(str(folder / f"{i:03d}.png"), rng.integers(0, 255, (40, 40, 3), dtype=np.uint8))
    (folder / "hazards.csv").write_text("start_s,end_s,what\n0.5,1.5,bin\n")
    for argv in (["replay", str(folder), "--out", str(tmp_path / "r"), "--model", str(tiny_model), "--no-video"],
                 ["tune", "--walks", str(folder), "--out", str(tmp_path / "t.yaml"), "--model", str(tiny_model)]):
        assert main(argv) == 2, argv
        err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("walkaid:")]
        assert len(err) == 1 and "hazards.csv: a hazards file is read only in a recorded walk folder" in err[0], (argv, err)
        assert f"walkaid run --camera {folder} --record WALK" in err[0]
    assert not any((tmp_path / name).exists() for name in ("r", "t.yaml"))


def test_a_damaged_first_frame_is_refused_before_force_clears_the_earlier_report(tmp_path, tiny_model, capsys):
    """Found by an audit: --force cleared a good earlier report, then the first image failed to decode."""
    folder = tmp_path / "images"
    folder.mkdir()
    (folder / "000.jpg").write_bytes(b"not a jpeg")
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"kept": true}')
    argv = ["replay", str(folder), "--out", str(out), "--model", str(tiny_model), "--no-video", "--force"]
    assert main(argv) == 2
    assert "000.jpg: cannot read the image" in capsys.readouterr().err
    assert (out / "summary.json").read_text() == '{"kept": true}'


def test_frames_that_are_no_fisheyes_view_are_warned_of(tmp_path, tiny_model, caplog):
    """Found by an audit: a rectilinear camera's frames (lit to their corners, where a fisheye sees nothing)
    replayed and adapted without a word."""
    folder = tmp_path / "images"
    folder.mkdir()
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:40, 0:40]
    circle = np.hypot(xx - 19.5, yy - 19.5) <= 20
    for i in range(6):
        cv2.imwrite(str(folder / f"{i}.png"), rng.integers(60, 255, (40, 40, 3), dtype=np.uint8))
    run_replay(folder, tmp_path / "o1", WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False)
    assert "of the frame outside the fisheye circle is lit, where a fisheye sees nothing" in caplog.text
    events = [json.loads(line) for line in (tmp_path / "o1" / "events.jsonl").read_text().splitlines()]
    (view,) = [e for e in events if e.get("event") == "camera_view"]  # in the walk's event log too, where a tester looks
    assert view["warning"].startswith("frames 40x40: ") and "outside the fisheye circle is lit" in view["warning"]
    assert view["fault"] is True
    caplog.clear()
    for i in range(6):  # the same, seen through a fisheye: dark outside its circle
        cv2.imwrite(str(folder / f"{i}.png"), rng.integers(60, 255, (40, 40, 3), dtype=np.uint8) * circle[..., None])
    summary = run_replay(folder, tmp_path / "o2", WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False)
    assert "outside the fisheye circle" not in caplog.text and not summary["sounds"].get("fault")
    # a circle set for far larger frames: the fisheye's surround lies off the frame, and the model reads black there
    wide = tmp_path / "wide"
    wide.mkdir()
    yy, xx = np.mgrid[0:96, 0:96]
    for i in range(6):
        texture = cv2.GaussianBlur(rng.integers(60, 255, (96, 96, 3), dtype=np.uint8), (5, 5), 0)
        cv2.imwrite(str(wide / f"{i}.png"), texture * (np.hypot(xx - 47.5, yy - 47.5) <= 48)[..., None].astype(np.uint8))
    config = WalkaidConfig.model_validate({"fisheye": {"radius_px": 200}})
    summary = run_replay(wide, tmp_path / "o3", config, model_path=str(tiny_model), progress=False, video=False)
    assert "the fisheye circle in these frames measures centre (47." in caplog.text and "radius 200.0 px" in caplog.text
    assert summary["sounds"].get("fault")  # what the wearer would have heard
    caplog.clear()
    for i in range(3, 6):  # three photos: fewer than the verdict waits for, judged when the replay ends
        (folder / f"{i}.png").unlink()
    for i in range(3):
        cv2.imwrite(str(folder / f"{i}.png"), rng.integers(60, 255, (40, 40, 3), dtype=np.uint8))
    run_replay(folder, tmp_path / "o4", WalkaidConfig(), model_path=str(tiny_model), progress=False, video=False)
    assert "of the frame outside the fisheye circle is lit" in caplog.text
    events = [json.loads(line) for line in (tmp_path / "o4" / "events.jsonl").read_text().splitlines()]
    assert [e["event"] for e in events if e.get("event") in ("camera_view", "stop")] == ["camera_view", "stop"]


def test_a_config_that_masks_otherwise_than_the_model_was_trained_is_refused(tmp_path, sim_walk, capsys):
    from walkaid.export.frames import generated_frames
    from walkaid.export.script import export_model
    from walkaid.export.untrained import untrained_nets

    nets = untrained_nets(image_size=32, width=8, seed=0)
    model = tmp_path / "masked.fp32.pt"
    trained = {"normalisation": "rgb/127.5-1", "color": "RGB", "fisheye": {"lens": "single", "mask_outside": True}}
    export_model(nets, model, generated_frames(nets["gen"], calibration=4, verification=4), precision="fp32",
                 meta={"untrained": True, "preprocessing": trained})
    config = tmp_path / "walkaid.yaml"
    config.write_text("fisheye:\n  mask_outside: false\n")
    assert main(["replay", str(sim_walk), "--out", str(tmp_path / "out"), "--model", str(model), "--config", str(config)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "masked.fp32.pt was trained on frames with mask_outside: true" in err
    assert "fisheye.mask_outside is false" in err


@pytest.mark.parametrize("fps", ["-1", "0", "1e-9", "1000"])  # nan: the parser's (tests/test_cli.py)
def test_an_fps_no_camera_runs_at_is_refused_before_anything_is_written(tmp_path, tiny_model, capsys, fps):
    """1e-9 Hz once wrote a 4.3 GB audio track; nan and -1 a traceback or a one-tick report."""
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"{i:03d}.png"), np.zeros((32, 32, 3), np.uint8))
    assert main(["replay", str(folder), "--model", str(tiny_model), "--out", str(tmp_path / "o"), "--fps", fps]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--fps must be between 0.5 and 120 frames per second" in err[0]
    assert not (tmp_path / "o").exists()


def test_a_recorded_walk_is_timed_by_its_telemetry_not_by_fps(sim_walk, tiny_model, tmp_path, capsys):
    assert main(["replay", str(sim_walk), "--model", str(tiny_model), "--out", str(tmp_path / "o"), "--fps", "10"]) == 2
    assert "is a recorded walk, timed by its telemetry.csv; leave --fps out" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()



def test_a_stereo_model_on_a_mono_walk_is_one_line_not_a_quiet_walk(sim_walk, tmp_path, capsys):
    """Found by an audit: each frame failed as a model error (traceback in the log), and the replay reported
    0 false alarms, exit 0."""
    stereo = tmp_path / "stereo.fp32.pt"
    assert main(["export", "--untrained", "--channels", "6", "--fp32", "--out", str(stereo)]) == 0
    capsys.readouterr()
    out = tmp_path / "out"
    assert main(["replay", str(sim_walk), "--model", str(stereo), "--out", str(out), "--no-video"]) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("walkaid: error:")]
    assert len(errors) == 1 and "a stereo model (6 channels) reads stereo-sbs frames, but" in errors[0]
    assert errors[0].endswith("is a mono walk") and "Traceback" not in err
    assert not out.exists()  # refused before anything was written (found by a review: it blamed the fisheye centre)


class _FailingModel:
    """A model that raises on every frame (not a setting: a broken network)."""

    input_size, channels = 8, 3

    def initial_state(self):
        return None

    def step(self, x, state):
        raise RuntimeError("broken")


def test_a_model_that_fails_on_every_frame_leaves_nothing_to_score(sim_walk, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(UserError, match=r"the model gave no probability for any of the \d+ frames it was given "
                                        r"\(model error: RuntimeError: broken\)"):
        run_replay(sim_walk, out, WalkaidConfig(), model=_FailingModel(), progress=False, video=False)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True and "no probability" in summary["reason"]
    stop = json.loads((out / "events.jsonl").read_text().splitlines()[-1])
    assert stop["event"] == "stop" and stop["partial"] == summary["reason"]  # found by a review: it said null


def test_tune_refuses_a_walk_the_model_gave_no_probability_for(sim_walk, tmp_path):
    from walkaid.replay.tune import record_trace

    weights = tmp_path / "failing.pt"
    weights.write_bytes(b"stands for the model file (the cache key hashes it)")
    with pytest.raises(UserError, match="the model gave no probability for any of the"):
        record_trace(sim_walk, WalkaidConfig(), _FailingModel(), str(weights), use_cache=False)


def test_a_damaged_tune_cache_entry_is_recorded_again(sim_walk, tiny_model, tmp_path, caplog):
    """Found by an audit: a truncated cache file was a traceback on every later `walkaid tune`."""
    from walkaid.replay.tune import record_trace
    from walkaid.resources import cache_dir
    from walkaid.runtime.model import load_model

    model = load_model(str(tiny_model))
    first = record_trace(sim_walk, WalkaidConfig(), model, str(tiny_model))
    (entry,) = (cache_dir() / "tune").glob("*.npz")
    for damage in (entry.read_bytes()[:100], b"not a cache entry at all"):
        entry.write_bytes(damage)
        again = record_trace(sim_walk, WalkaidConfig(), load_model(str(tiny_model)), str(tiny_model))
        assert np.array_equal(again.p, first.p) and np.array_equal(again.frame, first.frame)
        assert "is unreadable" in caplog.text and "recording it again" in caplog.text
        caplog.clear()
    assert np.array_equal(np.load(entry)["p"], first.p)  # written whole again


def test_a_dual_fisheye_walk_replays_through_the_lens_the_config_names(tmp_path, tiny_model, capsys):
    """Found by a caregiver's walk-through: `walkaid run --record` records a dual fisheye (fisheye.lens: dual-left)
    as a stereo-sbs walk, which replay, tune and adapt then refused for a mono model, though run plays it."""
    from walkaid.data.walk import CameraModel, WalkMeta
    from walkaid.data.walk_writer import WalkWriter

    walk = tmp_path / "dual"
    meta = WalkMeta(fps=3.0, width_px=64, height_px=32, camera=CameraModel(), source="test", building="home", layout="stereo-sbs")
    rng = np.random.default_rng(0)
    with WalkWriter(walk, meta, video="png") as writer:
        for i in range(12):
            writer.add(rng.integers(0, 255, (32, 64, 3), dtype=np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    argv = ["replay", str(walk), "--model", str(tiny_model), "--no-video"]
    assert main([*argv, "--out", str(tmp_path / "r1")]) == 2
    assert "a stereo-sbs walk (a dual fisheye's two lenses side by side)" in capsys.readouterr().err
    (tmp_path / "dual.yaml").write_text("fisheye:\n  lens: dual-left\n")
    assert main([*argv, "--out", str(tmp_path / "r2"), "--config", str(tmp_path / "dual.yaml")]) == 0
    assert json.loads((tmp_path / "r2" / "summary.json").read_text())["ticks"] == 12


def test_small_slips_of_a_caregiver_get_a_line_that_names_them(tmp_path, sim_walk, capsys):
    """Found by a caregiver's walk-through: replay --force wrote its report among a recorded walk's files; adapt
    called a walk folder given as --model a training run; --exclude 12,5-16 got no word on the comma; a square
    single-lens frame read as dual-left was asked whether it was a dual fisheye with lens dual-left."""
    from walkaid.config import FisheyeConfig
    from walkaid.data.fisheye import surround_words

    other = tmp_path / "walk"
    shutil.copytree(sim_walk, other)
    assert main(["replay", str(sim_walk), "--out", str(other), "--force", "--no-video"]) == 2
    assert f"--out {other}: a recorded walk (walk.yaml); give the report a folder of its own" in capsys.readouterr().err
    assert main(["adapt", str(sim_walk), "--model", str(other), "--out", str(tmp_path / "m.fp32.pt")]) == 2
    assert f"{other}: a recorded walk, not a model" in capsys.readouterr().err
    assert main(["adapt", str(sim_walk), "--model", str(other), "--out", str(tmp_path / "m.fp32.pt"),
                 "--exclude", "12,5-16"]) == 2  # said first, before the model is read
    assert "(a decimal point, not a comma: 12.5-16)" in capsys.readouterr().err
    assert "a single fisheye with fisheye.lens: dual-left?" in surround_words([0.9] * 5, FisheyeConfig(lens="dual-left"))
    assert "a dual fisheye with fisheye.lens: single?" in surround_words([0.9] * 5, FisheyeConfig())
