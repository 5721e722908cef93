"""One answer to "what is this input": the same kinds, and the same refusals, for run and replay."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from walkaid.cli import main
from walkaid.data.walk import WalkMeta
from walkaid.data.walk_writer import WalkWriter
from walkaid.errors import UserError
from walkaid.replay.inputs import open_input
from walkaid.runtime.clock import VirtualClock
from walkaid.runtime.inputs import FILE_KINDS, input_kind

from .fakes import read_each_tick


def _image_folder(path, count=4):
    path.mkdir()
    for i in range(count):
        cv2.imwrite(str(path / f"{i:03d}.png"), np.full((24, 32, 3), 40 * i, np.uint8))
    return path


def _walk(path):
    with WalkWriter(path, WalkMeta(fps=3.0, width_px=32, height_px=24), video="png") as writer:
        for i in range(3):
            writer.add(np.full((24, 32, 3), 50 * i, np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    return path


def test_each_kind_of_input(tmp_path):
    video = tmp_path / "clip.avi"
    video.write_bytes(b"decoded later")
    assert input_kind(0) == input_kind("2") == "camera"
    assert input_kind("rtsp://camera.local/stream") == "stream"
    assert input_kind("/dev/null") == "device"
    assert input_kind(_walk(tmp_path / "walk")) == "walk"
    assert input_kind(_image_folder(tmp_path / "images")) == "images"
    assert input_kind(video) == input_kind(str(video), FILE_KINDS) == "video"


@pytest.mark.parametrize("name, allowed, message", [
    (-1, None, "a camera index is 0 or more"),
    ("/dev/video-none", None, "no such device"),
    ("{tmp}/missing.mp4", None, "no such file, folder or device"),
    ("{tmp}/missing.mp4", FILE_KINDS, "no such file or folder (allowed: a recorded walk folder, a video file or a folder of images)"),
    ("{tmp}", None, "an empty folder (no walk.yaml and no images"),
    ("{tmp}/one.png", FILE_KINDS, "a single image"),
    ("0", FILE_KINDS, "0: a camera, not a file"),
    ("", None, "'': empty: no camera, file or folder named"),  # found by an audit: it ran the current folder's images
    (" ", FILE_KINDS, "' ': empty"),
    ("{tmp}/walkaid.yaml", FILE_KINDS, "walkaid.yaml: a config file (give it as --config), not a video"),  # mixed up
    ("{tmp}/gonet-t.fp32.pt", None, "gonet-t.fp32.pt: a model file (give it as --model), not a video"),
])
def test_what_is_not_an_input_is_one_line_saying_what_is_allowed(tmp_path, name, allowed, message):
    for name_ in ("one.png", "walkaid.yaml", "gonet-t.fp32.pt"):  # files named as what they are: refused by name,
        (tmp_path / name_).write_bytes(b"")  # before decoding
    if isinstance(name, str):
        name = name.format(tmp=tmp_path / "empty" if name == "{tmp}" else tmp_path)
        (tmp_path / "empty").mkdir(exist_ok=True)
    with pytest.raises(UserError) as raised:
        input_kind(name) if allowed is None else input_kind(name, allowed)
    text = str(raised.value)
    assert message in text and "\n" not in text and "allowed:" in text


def test_run_plays_an_image_folder_that_replay_accepts(tmp_path, stub):
    from walkaid.config import CameraConfig
    from walkaid.runtime.camera import make_source
    from walkaid.runtime.sources import ImageFolderSource

    folder = _image_folder(tmp_path / "images")
    assert open_input(folder).kind == "images" and open_input(folder).frame_count == 4
    clock = VirtualClock()
    source = make_source(CameraConfig(device=str(folder)), clock)
    assert isinstance(source, ImageFolderSource)
    source.open()
    got = [int(frame.image_bgr[0, 0, 0]) for frame in read_each_tick(source, clock, 6)]
    source.close()
    assert got == [0, 40, 80, 120] and source.finished  # every image once, in name order, 1/3 s apart

    config = tmp_path / "walkaid.yaml"
    config.write_text(f"audio:\n  backend: recording\n  recording_path: {tmp_path / 'audio.wav'}\n"
                      f"logging:\n  event_log: {tmp_path / 'events.jsonl'}\n")  # nothing in the current folder
    assert main(["run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", str(folder)]) == 0
    ticks = [line for line in (tmp_path / "events.jsonl").read_text().splitlines() if '"tick"' in line]
    assert len(ticks) >= 4  # it ran until the folder's last image


def test_a_folder_of_walks_or_of_other_files_is_not_called_empty(tmp_path):
    """Found by a helper: `--camera walks` (a folder holding walks) said "an empty folder"."""
    for name in ("monday", "tuesday"):
        _walk(tmp_path / "walks" / name)
    with pytest.raises(UserError, match=r"a folder of 2 walks \(monday, tuesday\), not one walk: name one"):
        input_kind(tmp_path / "walks")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "readme.txt").write_text("x")
    with pytest.raises(UserError, match="a folder with no walk.yaml and no images"):
        input_kind(tmp_path / "notes")


def test_a_subfolder_that_may_not_be_searched_does_not_hide_what_the_folder_is(tmp_path, monkeypatch):
    """Found by a reviewer: a USB stick's root-only lost+found made the folder-of-walks check a permission error."""
    (tmp_path / "stick" / "lost+found").mkdir(parents=True)
    (tmp_path / "stick" / "notes.txt").write_text("x")
    is_file = Path.is_file

    def locked(self):
        if self.parent.name == "lost+found":
            raise PermissionError(13, "Permission denied", str(self))
        return is_file(self)

    monkeypatch.setattr(Path, "is_file", locked)
    with pytest.raises(UserError, match="a folder with no walk.yaml and no images"):
        input_kind(tmp_path / "stick")


def test_an_image_folder_plays_in_the_order_its_names_number_the_frames(tmp_path):
    """Found by an audit: a plain sort played frame10-frame12 right after frame1, so every time in a
    hazards file or an --exclude named other frames; a Mac's hidden ._frame1.jpg stopped the folder at frame 0."""
    from walkaid.runtime.inputs import image_frames

    for i in range(1, 13):
        cv2.imwrite(str(tmp_path / f"frame{i}.png"), np.full((16, 16, 3), i * 10, np.uint8))
    (tmp_path / "._frame1.png").write_bytes(b"\x00\x05\x16\x07 AppleDouble, not an image")
    frames = list(image_frames(tmp_path, fps=3.0))
    assert [int(f.image_bgr[0, 0, 0]) // 10 for f in frames] == list(range(1, 13))
    assert [f.t_s for f in frames[:3]] == [0.0, 1 / 3, 2 / 3]



def test_a_jpeg_cut_short_is_one_line_naming_it_not_a_frame_half_grey(tmp_path):
    """Found by an audit: OpenCV decodes a truncated JPEG with its missing rows grey, and the model read it."""
    from walkaid.runtime.inputs import image_frames

    rng = np.random.default_rng(0)
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"{i}.jpg"), rng.integers(0, 255, (64, 64, 3), dtype=np.uint8))
    whole = (tmp_path / "1.jpg").read_bytes()
    (tmp_path / "1.jpg").write_bytes(whole[: len(whole) * 8 // 10])
    frames = image_frames(tmp_path)
    assert next(frames).index == 0
    with pytest.raises(UserError, match=r"1\.jpg: a JPEG cut short \(it ends before its end marker"):
        next(frames)
    (tmp_path / "1.jpg").write_bytes(whole + b"\x00" * 100)  # padding after the end marker is a whole image
    assert [f.index for f in image_frames(tmp_path)] == [0, 1, 2]


def test_a_motion_photo_is_a_whole_jpeg_and_a_thumbnails_end_marker_does_not_hide_a_cut(tmp_path):
    """Found by a review: a phone's motion photo (a video appended after the JPEG's end marker) was refused as
    cut short; and a cut JPEG whose EXIF thumbnail's end marker lay near its end passed."""
    from walkaid.data.image_files import jpeg_complete, read_image

    rng = np.random.default_rng(0)
    ok, coded = cv2.imencode(".jpg", rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) // 16 + 100)
    whole = coded.tobytes()
    assert len(whole) < 3000  # small enough that the thumbnail's end marker lies in the cut file's last 4 KiB
    motion = whole + b"\x00\x00\x00\x18ftypmp42" + rng.integers(0, 255, 200_000, dtype=np.uint8).tobytes()
    (tmp_path / "PXL_1.MP.jpg").write_bytes(motion)
    assert read_image(tmp_path / "PXL_1.MP.jpg").shape == (64, 64, 3)
    thumbnail = b"Exif\x00\x00" + whole[:200] + b"\xff\xd9"  # an APP1 segment holding a JPEG's end marker
    with_thumbnail = whole[:2] + b"\xff\xe1" + (len(thumbnail) + 2).to_bytes(2, "big") + thumbnail + whole[2:]
    assert jpeg_complete(with_thumbnail) and cv2.imdecode(np.frombuffer(with_thumbnail, np.uint8), cv2.IMREAD_COLOR) is not None
    dqt = whole.index(b"\xff\xdb")
    stray = whole[:dqt] + b"\x00\x00" + whole[dqt:]  # bytes before a marker, which libjpeg skips (found by a review)
    assert jpeg_complete(stray) and cv2.imdecode(np.frombuffer(stray, np.uint8), cv2.IMREAD_COLOR) is not None
    cut = with_thumbnail[: len(with_thumbnail) - 300]
    assert b"\xff\xd9" in cut[-4096:] and not jpeg_complete(cut)
    (tmp_path / "cut.jpg").write_bytes(cut)
    with pytest.raises(UserError, match="cut.jpg: a JPEG cut short"):
        read_image(tmp_path / "cut.jpg")


def test_a_phone_photo_turned_by_its_exif_orientation_is_read_turned_and_an_unreadable_file_is_named(tmp_path):
    """read_image decodes the bytes it read for the end-marker check (it read each JPEG twice), as imread does:
    a photo taken in portrait and stored landscape (EXIF orientation 6, "turn 90 degrees clockwise") is turned."""
    from walkaid.data.image_files import read_image

    image = np.zeros((40, 80, 3), np.uint8)
    image[:, :40] = 255  # left half white
    ok, coded = cv2.imencode(".jpg", image)
    tiff = b"MM\x00\x2a\x00\x00\x00\x08" + b"\x00\x01" + b"\x01\x12\x00\x03\x00\x00\x00\x01\x00\x06\x00\x00" + b"\x00" * 4
    app1 = b"Exif\x00\x00" + tiff
    photo = coded.tobytes()[:2] + b"\xff\xe1" + (len(app1) + 2).to_bytes(2, "big") + app1 + coded.tobytes()[2:]
    (tmp_path / "portrait.jpg").write_bytes(photo)
    turned = read_image(tmp_path / "portrait.jpg")
    assert turned.shape == (80, 40, 3) and turned[:40].mean() > 200 > 50 > turned[40:].mean()  # white on top
    assert np.array_equal(turned, cv2.imread(str(tmp_path / "portrait.jpg"), cv2.IMREAD_COLOR))
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(UserError, match="empty.png: cannot read the image"):
        read_image(tmp_path / "empty.png")
    (tmp_path / "folder.jpg").mkdir()
    with pytest.raises(UserError, match="folder.jpg: cannot read the image"):
        read_image(tmp_path / "folder.jpg")


def test_names_sort_by_their_ascii_numbers_whatever_else_they_hold():
    from walkaid.data.image_files import name_order

    names = ["a1\u00b22.jpg", "a10.jpg", "a3.jpg", "\u2460.jpg"]  # a superscript two and a circled one are text
    assert [n for n in sorted(names, key=lambda n: name_order(Path(n)))] == ["a1\u00b22.jpg", "a3.jpg", "a10.jpg", "\u2460.jpg"]
    assert sorted(["1\u06632.jpg", "1a2.jpg"], key=lambda n: name_order(Path(n))) == ["1a2.jpg", "1\u06632.jpg"]  # an Arabic three


def test_a_video_is_timed_by_its_frames_stamps_where_its_rate_varies(tmp_path, monkeypatch):
    """Found by an audit: a phone's variable-rate video was timed by its nominal rate, frame 30 at 2.5 s
    where it was shown at 1.0 s, so hazards.csv and --exclude seconds named other frames."""
    from walkaid.replay.inputs import open_input
    from walkaid.runtime import inputs

    stamps_ms = [0.0, 33.3, 66.7, 100.0, 233.3, 366.7, 366.7, 500.0]  # 30 fps, then 7.5 fps; one stamp repeated

    class VariableRate:
        def __init__(self, _path, *_api_and_params):
            self.i = -1

        def isOpened(self):
            return True

        def get(self, prop):
            return {cv2.CAP_PROP_FPS: 12.0, cv2.CAP_PROP_FRAME_COUNT: len(stamps_ms)}.get(prop, stamps_ms[max(self.i, 0)])

        def read(self):
            self.i += 1
            return (True, np.zeros((8, 8, 3), np.uint8)) if self.i < len(stamps_ms) else (False, None)

        def release(self):
            pass

    monkeypatch.setattr(cv2, "VideoCapture", VariableRate)
    times = [round(f.t_s, 4) for f in inputs.video_frames(tmp_path / "phone.mp4")]
    assert times == [0.0, 0.0333, 0.0667, 0.1, 0.2333, 0.3667, round(0.3667 + 1 / 12, 4), 0.5]
    assert [round(f.t_s, 4) for f in inputs.video_frames(tmp_path / "phone.mp4", fps=3.0)] == [round(i / 3, 4) for i in range(8)]
    (tmp_path / "phone.mp4").write_bytes(b"")  # replay, tune and adapt open it as an input: the same times
    assert [round(f.t_s, 4) for f in open_input(tmp_path / "phone.mp4").frames()] == times  # (found by a review: 1/12 s apart)
    assert [round(f.t_s, 4) for f in open_input(tmp_path / "phone.mp4", fps=3.0).frames()] == [round(i / 3, 4) for i in range(8)]
    stamps_ms[:] = [0.0] * 8  # no stamps: the nominal rate
    assert [round(f.t_s, 4) for f in inputs.video_frames(tmp_path / "phone.mp4")] == [round(i / 12, 4) for i in range(8)]
