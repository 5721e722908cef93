"""Recorded walk folders: round trips and the errors for broken walks."""

from __future__ import annotations


import numpy as np
import pytest

from walkaid.data.walk import LabelRow, TruthRow, WalkMeta, open_walk, read_meta
from walkaid.data.walk_writer import WalkWriter, write_labels
from walkaid.errors import UserError

from .helpers import write_walk


@pytest.mark.parametrize("video", ["png", "jpg", "mp4"])
def test_round_trip(tmp_path, video):
    speeds = [0.0, 0.5, 1.0, 1.2, 0.1, 0.9, 1.1]
    truth = [True, False, True, True, False, True, True]
    # 64 px so that mp4's lossy blocks still keep flat colours close.
    write_walk(tmp_path / "w", speeds, building="lab", video=video, truth=truth, depth=True, size_px=64)
    walk = open_walk(tmp_path / "w")
    assert len(walk) == len(speeds)
    assert walk.meta.building == "lab" and walk.meta.frames == len(speeds)
    np.testing.assert_allclose(walk.telemetry["speed_mps"], speeds)
    np.testing.assert_allclose(walk.telemetry["t_s"], np.arange(len(speeds)) / 3.0)
    assert walk.truth["traversable"].tolist() == [int(t) for t in truth]
    assert walk.truth["hazard_type"][1] == "box" and walk.truth["hazard_type"][0] == ""
    assert np.isnan(walk.truth["hazard_distance_m"][0]) and walk.truth["hazard_distance_m"][1] == 1.5
    assert len(walk.labels) == 0
    np.testing.assert_allclose(np.asarray(walk.depth())[:, 0, 0], 1.0 + np.arange(len(speeds)))
    frames = list(walk.frames())
    assert [f.index for f in frames] == list(range(len(speeds)))
    rng = np.random.default_rng(0)
    from .helpers import fisheye_frame

    for f in frames:
        expected = fisheye_frame(64, 64, (f.index * 7) % 200, rng)
        error = np.abs(f.image_bgr.astype(int) - expected).mean()
        assert error < {"png": 0.01, "jpg": 8, "mp4": 12}[video], (f.index, error)
    part = list(walk.frames(start=3, stop=5))
    assert [f.index for f in part] == [3, 4]
    np.testing.assert_array_equal(part[0].image_bgr, frames[3].image_bgr)


def test_labels_round_trip_and_validation(tmp_path):
    write_walk(tmp_path / "w", [1.0] * 4)
    write_labels(tmp_path / "w", [LabelRow(2, 2 / 3, 1, "auto"), LabelRow(0, 0.0, 0, "hand", 0.25)])
    walk = open_walk(tmp_path / "w")
    assert walk.labels["frame"].tolist() == [0, 2]
    assert walk.labels["source"].tolist() == ["hand", "auto"]
    assert walk.labels["probability"][0] == 0.25 and np.isnan(walk.labels["probability"][1])
    with pytest.raises(UserError, match="labels.csv.*frame 9"):
        write_labels(tmp_path / "w", [LabelRow(9, 3.0, 1, "auto")])
    # A hand-edited labels.csv pointing past the end is refused when the walk is opened.
    with open(tmp_path / "w" / "labels.csv", "a") as f:
        f.write("7,2.3,1,auto,\n")
    with pytest.raises(UserError, match=r"labels\.csv:4: label for frame 7"):
        open_walk(tmp_path / "w")


def test_missing_telemetry(tmp_path):
    write_walk(tmp_path / "w", [1.0] * 3)
    (tmp_path / "w" / "telemetry.csv").unlink()
    with pytest.raises(UserError, match="telemetry.csv: missing"):
        open_walk(tmp_path / "w")


def test_missing_walk_and_bad_yaml(tmp_path):
    with pytest.raises(UserError, match="no such walk folder"):
        open_walk(tmp_path / "nope")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(UserError, match="notes.txt: a file, not a walk folder"):
        open_walk(tmp_path / "notes.txt")
    write_walk(tmp_path / "w", [1.0] * 3)
    for text, message in [
        ("fps: [3\n", r"walk\.yaml:\d+: not valid YAML"),
        ("format: walkaid-walk/1\nfps: 3\n", r"walk\.yaml: missing width_px"),
        # found by a helper: a key given twice was read as its last value, where a config refuses it
        ("format: walkaid-walk/1\nfps: 3\nwidth_px: 32\nheight_px: 24\nfps: 30\n",
         r"walk\.yaml:5: fps: duplicate key \(first given at line 2\)"),
        ("- fps\n", r"walk\.yaml:1: walk\.yaml must be a mapping of keys, not a list"),
    ]:
        (tmp_path / "w" / "walk.yaml").write_text(text)
        with pytest.raises(UserError, match=message):
            open_walk(tmp_path / "w")


@pytest.mark.parametrize("edit, message", [
    ({"camera": {"radius_px": "abc"}}, "camera.radius_px must be a number, got 'abc'"),
    ({"camera": {"cx_px": [1, 2]}}, "camera.cx_px must be a number"),
    ({"camera": {"cx_px": float("nan")}}, "camera.cx_px must lie in the lens image"),
    ({"camera": {"cy_px": -3}}, "camera.cy_px must lie in the lens image"),
    ({"camera": {"radius_px": 0}}, "camera.radius_px must be above 0"),
    ({"camera": {"radius_px": 1e12}}, "camera.radius_px must be above 0"),
    ({"camera": {"fov_deg": "wide"}}, "camera.fov_deg must be a number"),
    ({"camera": {"fov_deg": 220}}, "camera must be model equidistant with fov_deg 180 (the only lens walkaid models)"),
    ({"camera": {"model": "rectilinear"}}, "camera must be model equidistant"),
    ({"camera_height_m": "tall"}, "camera_height_m must be a number"),
    ({"camera_height_m": 9.0}, "camera_height_m must be from 0.2 to 2.5"),
    ({"fps": True}, "fps must be a number"),
])
def test_a_walks_camera_and_height_are_checked(tmp_path, edit, message):
    import yaml

    write_walk(tmp_path / "w", [1.0] * 3)
    assert open_walk(tmp_path / "w").meta.camera.model == "equidistant"  # as written: fine
    file = tmp_path / "w" / "walk.yaml"
    meta = yaml.safe_load(file.read_text())
    meta.update({k: ({**meta.get(k, {}), **v} if isinstance(v, dict) else v) for k, v in edit.items()})
    file.write_text(yaml.safe_dump(meta))
    with pytest.raises(UserError, match=r"walk\.yaml: " + __import__("re").escape(message)):
        open_walk(tmp_path / "w")


@pytest.mark.parametrize("speed, accepted", [("nan", True), ("0.0", True), ("-5", False), ("inf", False)])
def test_a_walks_speed_is_a_magnitude_or_unknown(tmp_path, speed, accepted):
    write_walk(tmp_path / "w", [1.0] * 3)
    file = tmp_path / "w" / "telemetry.csv"
    lines = file.read_text().splitlines()
    frame, t_s, _, yaw = lines[2].split(",")
    lines[2] = ",".join([frame, t_s, speed, yaw])
    file.write_text("\n".join(lines) + "\n")
    if accepted:  # nan: a recording without a speed sensor
        assert len(open_walk(tmp_path / "w").telemetry) == 3
    else:
        with pytest.raises(UserError, match=r"telemetry\.csv:3: speed_mps must be 0 or more \(m/s\), or nan where unknown"):
            open_walk(tmp_path / "w")


def _edit_row(file, line: int, column: int, value: str) -> None:
    lines = file.read_text().splitlines()
    cells = lines[line - 1].split(",")
    cells[column] = value
    lines[line - 1] = ",".join(cells)
    file.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("name", ["telemetry.csv", "truth.csv", "labels.csv"])
@pytest.mark.parametrize("frame", ["nan", "inf", "3000000001", "1.5", "-1"])
def test_a_frame_that_is_not_a_whole_number_is_one_line(tmp_path, name, frame):
    """Until session 29 nan and inf crashed every command opening the walk, and 1.5 was read as 1."""
    write_walk(tmp_path / "w", [1.0] * 3, truth=[True] * 3)
    write_labels(tmp_path / "w", [LabelRow(0, 0.0, 1, "hand"), LabelRow(1, 1 / 3, 1, "hand")])
    _edit_row(tmp_path / "w" / name, 3, 0, frame)
    with pytest.raises(UserError, match=rf"{name}:3: frame must be a whole number, 0 or more, got '{frame}'"):
        open_walk(tmp_path / "w")


@pytest.mark.parametrize("column, value, message", [
    (4, "2.0", "probability must be 0 to 1, or empty, got '2.0'"),
    (4, "nan", "probability must be 0 to 1, or empty, got 'nan'"),  # empty is the word for "none"
    (1, "nan", "t_s must be a finite number of seconds, got 'nan'"),
])
def test_a_label_rows_probability_and_time_are_checked(tmp_path, column, value, message):
    write_walk(tmp_path / "w", [1.0] * 3)
    write_labels(tmp_path / "w", [LabelRow(0, 0.0, 1, "hand", 0.5), LabelRow(1, 1 / 3, 1, "model", 0.75)])
    _edit_row(tmp_path / "w" / "labels.csv", 3, column, value)
    with pytest.raises(UserError, match=rf"labels\.csv:3: {__import__('re').escape(message)}"):
        open_walk(tmp_path / "w")


def test_labels_that_cannot_be_written_are_one_line_and_the_old_ones_stay(tmp_path, monkeypatch):
    from walkaid.data import walk_writer

    write_walk(tmp_path / "w", [1.0] * 3)
    write_labels(tmp_path / "w", [LabelRow(0, 0.0, 1, "hand")])
    before = (tmp_path / "w" / "labels.csv").read_text()

    def read_only(src, dst):  # as on a read-only card or share
        raise PermissionError(13, "Permission denied", str(dst))

    monkeypatch.setattr(walk_writer.os, "replace", read_only)
    with pytest.raises(UserError, match=r"labels\.csv: cannot write it \(Permission denied\)"):
        write_labels(tmp_path / "w", [LabelRow(1, 0.33, 0, "hand")])
    assert (tmp_path / "w" / "labels.csv").read_text() == before
    assert not list((tmp_path / "w").glob("*.tmp"))  # no half-written file left behind


def test_writing_labels_leaves_a_file_named_like_the_old_temporary_file_alone(tmp_path):
    write_walk(tmp_path / "w", [1.0] * 3)
    (tmp_path / "w" / "labels.csv.tmp").write_text("mine")  # was overwritten and renamed over labels.csv
    write_labels(tmp_path / "w", [LabelRow(0, 0.0, 1, "hand")])
    assert (tmp_path / "w" / "labels.csv.tmp").read_text() == "mine"
    assert open_walk(tmp_path / "w").labels["frame"].tolist() == [0]


def test_mismatched_counts(tmp_path):
    write_walk(tmp_path / "w", [1.0] * 5)
    lines = (tmp_path / "w" / "telemetry.csv").read_text().splitlines()
    (tmp_path / "w" / "telemetry.csv").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(UserError, match="telemetry.csv: 4 rows, but walk.yaml says 5"):
        open_walk(tmp_path / "w")
    write_walk(tmp_path / "v", [1.0] * 5)
    (tmp_path / "v" / "frames" / "000004.png").unlink()
    with pytest.raises(UserError, match="frames: 4 frames"):
        open_walk(tmp_path / "v")
    # one from the middle: named (a walk-through was told "1 frames" of a folder holding 4)
    write_walk(tmp_path / "m", [1.0] * 5)
    (tmp_path / "m" / "frames" / "000001.png").unlink()
    with pytest.raises(UserError, match=r"frames/000001\.png: missing, and walk.yaml and telemetry.csv say 5 frames "
                                        r"\(4 of them are there\)"):
        open_walk(tmp_path / "m")


def test_time_going_backwards(tmp_path):
    write_walk(tmp_path / "w", [1.0] * 4)
    path = tmp_path / "w" / "telemetry.csv"
    lines = path.read_text().splitlines()
    lines[3] = "2,0.1,1.0,0.0"  # frame 2 earlier than frame 1 (t=0.333)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"telemetry\.csv:4: time goes backwards"):
        open_walk(tmp_path / "w")


def test_truncated_mp4(tmp_path):
    write_walk(tmp_path / "w", [1.0] * 6, video="mp4", size_px=64)
    video = tmp_path / "w" / "video.mp4"
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError, match="video.mp4"):
        walk = open_walk(tmp_path / "w")
        list(walk.frames())


def test_writer_refuses_to_overwrite_and_crash_leaves_prefix(tmp_path):
    write_walk(tmp_path / "w", [1.0] * 2)
    meta = WalkMeta(fps=3.0, width_px=32, height_px=32)
    with pytest.raises(UserError, match="not empty"):
        WalkWriter(tmp_path / "w", meta)
    with pytest.raises(RuntimeError):
        with WalkWriter(tmp_path / "c", meta, video="png") as writer:
            for i in range(3):
                writer.add(np.zeros((32, 32, 3), np.uint8), t_s=i * 0.3, speed_mps=1.0, yaw_rate_rps=0.0,
                           truth=TruthRow(True), depth=np.zeros((32, 32)))
            # read while the writer is still open: what a crash (no close, no exit handler) would leave
            walk = open_walk(tmp_path / "c", allow_incomplete=True)
            assert len(walk) == 3 and len(list(walk.frames())) == 3 and walk.depth().shape == (3, 32, 32)
            assert walk.truth["traversable"].tolist() == [1, 1, 1]
            np.testing.assert_allclose(walk.telemetry["t_s"], [0.0, 0.3, 0.6])
            raise RuntimeError("simulated crash")
    assert read_meta(tmp_path / "c").frames is None
    with pytest.raises(UserError, match="the walk was cut short"):
        open_walk(tmp_path / "c")
    walk = open_walk(tmp_path / "c", allow_incomplete=True)
    assert len(walk) == 3 and len(list(walk.frames())) == 3 and walk.depth().shape == (3, 32, 32)


def test_writer_rejects_wrong_frame_and_time(tmp_path):
    with WalkWriter(tmp_path / "w", WalkMeta(fps=3.0, width_px=32, height_px=16), video="png") as writer:
        with pytest.raises(ValueError, match="uint8"):
            writer.add(np.zeros((32, 32, 3), np.uint8), t_s=0.0, speed_mps=0.0, yaw_rate_rps=0.0)
        writer.add(np.zeros((16, 32, 3), np.uint8), t_s=1.0, speed_mps=0.0, yaw_rate_rps=0.0)
        with pytest.raises(ValueError, match="t_s must increase"):
            writer.add(np.zeros((16, 32, 3), np.uint8), t_s=1.0, speed_mps=0.0, yaw_rate_rps=0.0)
    assert len(open_walk(tmp_path / "w")) == 1


def test_a_damaged_depth_file_stops_only_what_reads_depth_and_says_so_plainly(tmp_path):
    """Found by an audit: junk in depth.npy stopped replay and annotate (which never read depth), with numpy's
    advice to load the file unsafely."""
    write_walk(tmp_path / "w", [1.0, 1.0, 1.0], depth=True, size_px=32)
    (tmp_path / "w" / "depth.npy").write_bytes(b"junk")
    walk = open_walk(tmp_path / "w")  # replay, annotate and adapt open it as before
    assert len(list(walk.frames())) == 3
    for damage in (b"junk", b"", bytes(64), b"\x93NUM"):  # found by a review: these were "pickled objects"
        (tmp_path / "w" / "depth.npy").write_bytes(damage)
        with pytest.raises(UserError, match=r"depth.npy: not a .npy file \(no NumPy header") as raised:
            walk.depth()
        assert "allow_pickle" not in str(raised.value) and "pickled" not in str(raised.value)
    with pytest.raises(UserError, match="'': empty, not a walk folder's path"):
        open_walk("")  # found by a review: annotate '' annotated the current folder


def test_a_label_whose_time_is_not_its_frames_is_refused(tmp_path):
    """Found by an audit: a labels.csv row "3,99.0,0,hand," for a frame at 1.0 s was taken as it was."""
    write_walk(tmp_path / "w", [1.0] * 6, size_px=32)
    write_labels(tmp_path / "w", [LabelRow(3, 1.0, 0, "hand")])
    assert open_walk(tmp_path / "w").labels["frame"].tolist() == [3]
    write_labels(tmp_path / "w", [LabelRow(3, 99.0, 0, "hand")])
    with pytest.raises(UserError, match=r"labels.csv: the label of frame 3 says t_s 99, but frame 3 is at 1 s"):
        open_walk(tmp_path / "w")
