"""What an input names: the one answer for ``walkaid run`` (``camera.device``, ``--camera``) and
``walkaid replay`` / ``tune`` (INPUT).

:func:`input_kind` says which of these a name is, or raises one :class:`UserError` line that
says what is wrong and what is allowed:

- ``camera``: a camera index (``0``, ``"1"``), opened by OpenCV;
- ``stream``: a URL (``rtsp://...``), opened by OpenCV like a camera;
- ``device``: an existing ``/dev/...`` path (``/dev/video0``);
- ``walk``: a recorded walk folder (it holds ``walk.yaml``);
- ``images``: a folder of images, in the order their names number them, timed at ``fps`` (default :data:`IMAGE_FOLDER_FPS`);
- ``video``: any other file (OpenCV says whether it can decode it when it is opened).

The frame iterators for files (:func:`video_frames`, :func:`image_frames`) live here too, so
``run`` and ``replay`` decode a file alike and report a damaged one alike.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from walkaid.data.image_files import IMAGE_SUFFIXES, image_files, read_image
from walkaid.data.walk import META_FILE as WALK_META_FILE
from walkaid.errors import UserError
from walkaid.threads import open_video

# A folder of images has no frame rate of its own: it plays at the aid's rate.
IMAGE_FOLDER_FPS = 3.0

# Files a caregiver may give where a video was meant (a config or model mixed up with the input), named for what they are.
NOT_VIDEOS = {".yaml": "a config file (give it as --config)", ".yml": "a config file (give it as --config)",
              ".pt": "a model file (give it as --model)", ".ckpt": "a training checkpoint (give it as --model)",
              ".csv": "a table (a walk's truth.csv or hazards.csv belongs in its walk folder)", ".json": "a JSON file",
              ".txt": "a text file", ".md": "a text file", ".wav": "a sound file"}

LIVE_KINDS = ("camera", "stream", "device", "walk", "video", "images")  # walkaid run
FILE_KINDS = ("walk", "video", "images")  # walkaid replay, tune
_ALLOWED = {
    LIVE_KINDS: "a camera index such as 0, an existing /dev/videoN, a stream URL, a video file, a walk folder or a folder of images",
    FILE_KINDS: "a recorded walk folder, a video file or a folder of images",
}


@dataclass(frozen=True)
class TimedImage:
    index: int
    t_s: float
    image_bgr: np.ndarray


def input_kind(name: int | str | Path, allowed: tuple[str, ...] = LIVE_KINDS, allowed_words: str | None = None) -> str:
    """The kind of input ``name`` is (see the module doc); UserError when it is none of ``allowed`` (named by
    ``allowed_words`` where a command takes fewer kinds than those, as ``walkaid tune``)."""
    kind, problem = _checked(name, allowed, allowed_words)
    if problem is not None:
        raise UserError(f"{name if str(name).strip() else repr(str(name))}: {problem}")
    return kind


def input_problem(name: int | str | Path, allowed: tuple[str, ...] = LIVE_KINDS) -> str | None:
    """What :func:`input_kind` would refuse ``name`` for (what is wrong, then what is allowed), or None.

    ``walkaid config check`` asks this of ``camera.device``, so it refuses what ``walkaid run`` refuses.
    """
    return _checked(name, allowed)[1]


def _checked(name: int | str | Path, allowed: tuple[str, ...],
             allowed_words: str | None = None) -> tuple[str | None, str | None]:
    kind, problem = _classify(name)
    if problem is None and kind not in allowed:
        problem = f"a {kind}, not a file"
    if problem == "no such file, folder or device" and "device" not in allowed:
        problem = "no such file or folder"
    if problem is not None:
        return None, f"{problem} (allowed: {allowed_words or _ALLOWED.get(allowed, ', '.join(allowed))})"
    return kind, None


def _classify(name: int | str | Path) -> tuple[str | None, str | None]:
    """(kind, None) or (None, what is wrong)."""
    if isinstance(name, (str, Path)) and not str(name).strip():  # Path("") is "." : the current folder
        return None, "empty: no camera, file or folder named"
    if isinstance(name, int) or (isinstance(name, str) and name.isdigit()):
        return ("camera", None) if int(name) >= 0 else (None, "a camera index is 0 or more")
    text = str(name)
    if re.match(r"^[a-z][a-z0-9+.-]*://", text):
        return "stream", None
    path = Path(text)
    if text.startswith("/dev/"):
        return ("device", None) if path.exists() else (None, "no such device")
    if not path.exists():
        return None, "no such file, folder or device"
    if path.is_dir():
        if (path / WALK_META_FILE).exists():
            return "walk", None
        if image_files(path):
            return "images", None
        walks = sorted(p.name for p in path.iterdir() if _holds_walk(p))
        if walks:  # a folder of walks: name one of them
            return None, f"a folder of {len(walks)} walks ({', '.join(walks[:3])}{', ...' if len(walks) > 3 else ''}), not one walk: name one"
        suffixes = ", ".join(sorted(IMAGE_SUFFIXES))
        if not any(path.iterdir()):
            return None, f"an empty folder (no {WALK_META_FILE} and no images: {suffixes})"
        return None, f"a folder with no {WALK_META_FILE} and no images ({suffixes}) in it"
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return None, f"a single image; a folder of images plays as a camera, {IMAGE_FOLDER_FPS:g} per second: give the folder"
    if path.suffix.lower() in NOT_VIDEOS:
        return None, f"{NOT_VIDEOS[path.suffix.lower()]}, not a video"
    return "video", None


def _holds_walk(folder: Path) -> bool:
    try:
        return (folder / WALK_META_FILE).is_file()
    except OSError:  # a subfolder that may not be searched (a USB stick's lost+found)
        return False


def image_frames(folder: str | Path, fps: float = IMAGE_FOLDER_FPS) -> Iterator[TimedImage]:
    """The images of ``folder`` as frames ``fps`` apart; UserError for an unreadable image or a size change."""
    shape = None
    for index, file in enumerate(image_files(Path(folder))):
        image = read_image(file)
        if shape is None:
            shape = image.shape
        elif image.shape != shape:
            raise UserError(f"{file}: is {image.shape[1]}x{image.shape[0]}, the first image was {shape[1]}x{shape[0]} (one camera per folder)")
        yield TimedImage(index, index / fps, image)


def video_rate(nominal_fps: float, fps: float | None = None) -> float:
    """A video's frame rate: ``fps`` where given, else the container's (30 where it says none, or nonsense)."""
    return float(fps or (nominal_fps if math.isfinite(nominal_fps) and nominal_fps > 0 else 30.0))


def video_frames(path: str | Path, fps: float | None = None) -> Iterator[TimedImage]:
    """Decode a video file frame by frame, each at its own time stamp in the file (a phone's video has a
    frame rate that varies: its nominal rate would put the frames seconds off), or by its frame rate where
    the file has no usable stamps; ``fps`` times them at that rate instead.

    Raises UserError (one line naming the file) when it cannot be opened, when a frame's size
    changes, and when it ends before the frame count its container declares (truncated), so
    ``walkaid run`` and ``walkaid replay`` report a damaged file alike.
    """
    import cv2

    capture = open_video(path)
    index, count = 0, 0
    try:
        if not capture.isOpened():
            raise UserError(f"{path}: cannot open the video (truncated, or not a video OpenCV can read)")
        rate = video_rate(capture.get(cv2.CAP_PROP_FPS), fps)
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        shape, t_s, first_s, stamped = None, 0.0, 0.0, False
        while True:
            ok, image = capture.read()
            if not ok or image is None:
                break
            if shape is None:
                shape = image.shape
            elif image.shape != shape:
                raise UserError(f"{path}: frame {index} is {image.shape[1]}x{image.shape[0]}, the first was {shape[1]}x{shape[0]}")
            stamp_s = capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0  # the frame just read (FFmpeg's backend)
            if index == 0:
                first_s = stamp_s if math.isfinite(stamp_s) else 0.0
            elif index == 1:  # a file, or a backend, without stamps says 0 here: its frame rate times it all
                stamped = fps is None and math.isfinite(stamp_s) and stamp_s > first_s
            if not stamped:
                t_s = index / rate
            elif index:  # a stamp that does not move on (a damaged file) puts the frame a period after the last
                t_s = stamp_s - first_s if math.isfinite(stamp_s) and stamp_s - first_s > t_s else t_s + 1.0 / rate
            yield TimedImage(index, t_s, image)
            index += 1
    finally:
        capture.release()
    if count > 0 and index < count:
        raise UserError(f"{path}: the video ends after {index} of {count} frames (truncated?)")
