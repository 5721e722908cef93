"""What replay can read: a recorded walk folder, a plain video file, or a folder of images.

Which of them a path is, is decided by :func:`walkaid.runtime.inputs.input_kind`, as for
``walkaid run``. Each becomes one of the runtime's clock-paced frame sources (:mod:`walkaid.runtime.sources`),
so replay runs the live loop unchanged. Everything that can be checked before the first frame
is checked here and raised as one :class:`UserError` line; problems found only while decoding
(a video that ends early, an unreadable image) are raised from the frame iterator mid-replay,
and replay keeps what it wrote and marks it partial.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from walkaid.data.image_files import image_files
from walkaid.data.walk import Walk, open_walk, read_meta
from walkaid.errors import UserError
from walkaid.runtime.clock import Clock
from walkaid.runtime.inputs import FILE_KINDS, IMAGE_FOLDER_FPS, TimedImage, image_frames, input_kind, video_frames, video_rate
from walkaid.runtime.sources import PacedSource, ReadAhead
from walkaid.threads import open_video

log = logging.getLogger(__name__)

# Frames decoded ahead of the loop by a helper thread (decode overlaps inference on 2 cores).
PREFETCH_FRAMES = 8


@dataclass
class ReplayInput:
    """One input, opened and checked; ``make_source(clock)`` gives the loop its frames."""

    path: Path
    kind: str  # "walk" | "video" | "images"
    fps: float
    frame_count: int
    first_t_s: float
    duration_s: float  # from the first frame's time to one frame after the last
    walk: Walk | None
    frames: Callable[[], Iterable[TimedImage]]

    @property
    def truth(self) -> np.ndarray | None:
        return None if self.walk is None else self.walk.truth

    def hand_labels(self) -> dict[int, int]:
        """frame -> 1 traversable / 0 not, from labels.csv rows a person made (source "hand")."""
        if self.walk is None or not len(self.walk.labels):
            return {}
        labels = self.walk.labels
        hand = labels["source"] == "hand"
        return {int(f): int(v) for f, v in zip(labels["frame"][hand], labels["label"][hand])}

    def make_source(self, clock: Clock) -> PacedSource:
        return PacedSource(f"{self.kind} {self.path}", lambda: prefetched(self.frames()), clock)

    def check_model(self, model, lens: str = "single") -> None:
        """:meth:`check_channels` for ``model`` (an exported model, by its file's name)."""
        self.check_channels(getattr(model, "channels", 3), lens, getattr(model, "path", "the model"))

    def check_channels(self, channels: int, lens: str = "single", model_name: str = "the model") -> None:
        """Refuse a model of ``channels`` that cannot read this walk's frames: a stereo model on a mono
        walk, or a mono model on a stereo-sbs walk without ``lens`` (the config's ``fisheye.lens``)
        naming the half it reads, as the live loop reads a dual fisheye. A video or image folder says
        nothing of its layout."""
        from walkaid.data.fisheye import frame_layout

        if self.walk is None:
            return
        needs, has = frame_layout(channels), self.walk.meta.layout
        if needs == "mono" and has == "stereo-sbs":
            if lens == "single":
                raise UserError(f"{self.path}: a stereo-sbs walk (a dual fisheye's two lenses side by side) and {model_name} "
                                "reads one lens: say which in --config, fisheye.lens: dual-left or dual-right (as the "
                                "walk was recorded)")
            return
        if needs != has:
            raise UserError(f"{model_name}: a {'stereo' if needs == 'stereo-sbs' else 'mono'} "
                            f"model ({channels} channels) reads {needs} frames, but {self.path} is a {has} walk")


def prefetched(frames: Iterable[TimedImage], depth: int = PREFETCH_FRAMES) -> Iterator[TimedImage]:
    """Decode ``frames`` in a helper thread, ``depth`` ahead; its exceptions re-raise here, in order."""
    ahead = ReadAhead(frames, depth, name="walkaid-replay-decode")
    try:
        while (item := ahead.get()) is not ReadAhead.END:
            yield item
    finally:
        ahead.close()


# --fps: slower than one frame in 2 s is not a walk; faster than 120 Hz no camera of the aid runs
MIN_FPS, MAX_FPS = 0.5, 120.0


def refuse_repeated_walks(walks: Iterable[str | Path], flag: str = "--walks", why: str = "each walk is scored once") -> None:
    """One line when ``walks`` names a walk twice (as ``w`` and ``w/``, too): its hazards would count twice."""
    seen: dict[Path, str | Path] = {}
    for walk in walks:
        key = Path(walk).resolve()
        if key in seen:
            raise UserError(f"{flag}: {walk} is listed twice (as {seen[key]}); {why}")
        seen[key] = walk


def open_input(path: str | Path, fps: float | None = None, allowed_words: str | None = None) -> ReplayInput:
    """Open INPUT; ``fps`` times the frames of an image folder (default 3) or overrides a video's. A path that
    is no input names what is allowed (``allowed_words``: a command's own list)."""
    kind = input_kind(path, FILE_KINDS, allowed_words)
    path = Path(path)
    if fps is not None and not MIN_FPS <= fps <= MAX_FPS:
        raise UserError(f"--fps must be between {MIN_FPS:g} and {MAX_FPS:g} frames per second, got {fps:g}")
    if kind == "walk":
        if fps is not None:
            raise UserError(f"--fps: {path} is a recorded walk, timed by its telemetry.csv; leave --fps out")
        return _open_walk(path)
    if kind == "images":
        return _open_images(path, fps or IMAGE_FOLDER_FPS)
    return _open_video(path, fps)


def _open_walk(path: Path) -> ReplayInput:
    # A walk whose writer never finished (`walkaid run --record` killed or crashed) has no frame
    # count in walk.yaml; replay reads the prefix that every file agrees on, and says so.
    unfinished = read_meta(path).frames is None
    walk = open_walk(path, allow_incomplete=unfinished)
    if len(walk) == 0:
        raise UserError(f"{path}: the walk has no frames")
    if unfinished:
        log.warning("%s: the recording was not finished (crashed or killed?): replaying the %d frames it kept", path, len(walk))
    t_s = walk.telemetry["t_s"]
    step_s = 1.0 / walk.meta.fps
    return ReplayInput(
        path=path, kind="walk", fps=walk.meta.fps, frame_count=len(walk), first_t_s=float(t_s[0]),
        duration_s=float(t_s[-1] - t_s[0]) + step_s, walk=walk,
        frames=lambda: (TimedImage(f.index, f.t_s, f.image_bgr) for f in walk.frames()),
    )


def _open_video(path: Path, fps: float | None) -> ReplayInput:
    import cv2

    capture = open_video(path)
    try:
        if not capture.isOpened():
            raise UserError(f"{path}: cannot open the video (truncated, or not a video OpenCV can read)")
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        video_fps = capture.get(cv2.CAP_PROP_FPS)
        ok, _ = capture.read()
    finally:
        capture.release()
    if not ok:
        raise UserError(f"{path}: the video has no readable frames")
    rate = video_rate(video_fps, fps)  # for its duration; the frames keep their stamps

    def frames() -> Iterator[TimedImage]:
        return video_frames(path, fps)  # each at its own stamp, unless --fps times them

    return ReplayInput(path=path, kind="video", fps=rate, frame_count=count, first_t_s=0.0,
                       duration_s=max(count, 1) / rate, walk=None, frames=frames)


def _open_images(path: Path, fps: float) -> ReplayInput:
    from walkaid.data.hazard_spans import HAZARDS_FILE

    if (path / HAZARDS_FILE).exists():  # replay, tune and adapt would each ignore it: the hazard scored, learnt as clear
        raise UserError(f"{path / HAZARDS_FILE}: a hazards file is read only in a recorded walk folder (walk.yaml), whose "
                        f"frames carry the times it names; in a folder of images it would be ignored. Record the images as "
                        f"a walk first (walkaid run --camera {path} --record WALK) and put {HAZARDS_FILE} in WALK")
    count = len(image_files(path))
    return ReplayInput(path=path, kind="images", fps=fps, frame_count=count, first_t_s=0.0,
                       duration_s=count / fps, walk=None, frames=lambda: image_frames(path, fps))
