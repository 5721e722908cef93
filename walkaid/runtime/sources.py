"""Frame sources: the one interface the loop reads frames through, and the sources paced by the clock.

A source hands the loop the newest frame it has not handed out before, with its capture time
on the loop's clock. The loop never waits on hardware for long: the camera is read by a
grabber thread (:class:`walkaid.runtime.camera.CameraSource`), and the file and walk sources
here (a video file, a folder of images, a recorded or simulated walk) are paced by the clock
(the frame whose time has come), so a virtual clock replays them as fast as the model runs.

``read(not_before_s, timeout_s)`` may wait up to ``timeout_s`` for a frame captured at or
after ``not_before_s`` (the tick time): the loop uses a fresh frame rather than one that has
been waiting, which keeps capture-to-sound latency low. Clock-paced sources wait only for a
frame being decoded (a file read at most ``read_timeout_s``, 20 ms; its open ``open_timeout_s``).
:func:`walkaid.runtime.camera.make_source` picks the source ``camera.device`` names.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, Protocol

import numpy as np

from walkaid.errors import UserError
from walkaid.runtime.clock import Clock
from walkaid.runtime.inputs import IMAGE_FOLDER_FPS, TimedImage, image_frames, video_frames


@dataclass(frozen=True)
class Frame:
    """One BGR uint8 (H, W, 3) image and when it was captured (loop clock, seconds)."""

    image_bgr: np.ndarray
    capture_time_s: float
    index: int  # frame number within the source (a walk's frame index)
    source_t_s: float | None = None  # the frame's own time in a video or walk


class FrameSource(Protocol):
    """What the loop needs from a source of frames."""

    name: str
    #: why frames are not coming right now (for the log and the fault record); None = fine
    problem: str | None
    #: the source knows it is broken (a stuck read, a reopen the loop asked for); the loop
    #: also calls it lost after camera.lost_after_s without a good frame
    lost: bool
    #: a file or walk has no more frames (a camera never finishes)
    finished: bool

    def open(self) -> None:
        """Start; raise :class:`UserError` when the source is unusable (one clear line)."""

    def read(self, not_before_s: float | None = None, timeout_s: float = 0.0) -> Frame | None:
        """The newest frame not returned before, or None."""

    def reopen(self, problem: str) -> None:
        """The loop found the frames no good (``problem``: frozen): let go of the device and open it
        again; a file or walk has nothing to reopen. Sources never judge their frames themselves."""

    def close(self) -> None:
        """Release the device or file."""


class ReadAhead:
    """Decode ``items`` on a helper thread, ``depth`` ahead, so the reader never waits on the file.

    ``get(timeout_s)`` returns the next item, :attr:`END` after the last, or :attr:`NOT_YET`
    when none came within ``timeout_s`` (a pipe that stopped delivering); an exception the
    items raised is raised there, in order. ``timeout_s=None`` waits (replay: deterministic).
    """

    END = object()
    NOT_YET = object()

    def __init__(self, items: Iterable, depth: int = 8, name: str = "walkaid-decode"):
        self._slots: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._produce, args=(items,), name=name, daemon=True)
        self._thread.start()

    def _produce(self, items: Iterable) -> None:
        try:
            for item in items:
                while not self._stop.is_set():
                    try:
                        self._slots.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if self._stop.is_set():
                    return
            self._slots.put(self.END)
        except BaseException as exc:  # handed to the reader, which raises it where the item was due
            self._slots.put(exc)

    def get(self, timeout_s: float | None = None):
        try:
            item = self._slots.get(timeout=timeout_s)
        except queue.Empty:
            return self.NOT_YET
        if isinstance(item, BaseException):
            raise item
        return item

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


class PacedSource:
    """Frames from an iterable of :class:`TimedImage`, released by the clock.

    At clock time ``origin + (t_s - t_first)`` frame ``t_s`` becomes available; ``read`` returns
    the newest available one (older ones are skipped, as a camera would). With a virtual clock
    this replays as fast as the loop runs. With ``read_timeout_s`` the frames are decoded on a
    helper thread (:class:`ReadAhead`) and a read waits at most that long for one, so a file
    or pipe that stops delivering is a camera loss, never a hung loop.
    """

    # A frame due within this much of "now" counts as due (3 Hz ticks vs 3 fps frames).
    TOLERANCE_S = 1e-3

    def __init__(self, name: str, frames: Callable[[], Iterable[TimedImage]], clock: Clock,
                 read_timeout_s: float | None = None):
        self.name = name
        self._make_frames = frames
        self.clock = clock
        self.read_timeout_s = read_timeout_s
        self.problem: str | None = None
        self.lost = False
        self.finished = False
        self._error: Exception | None = None  # met while looking ahead: raised by the next read
        self._frames: Iterator[TimedImage] | None = None
        self._ahead: ReadAhead | None = None
        self._peek: TimedImage | None = None
        self._origin_s: float | None = None
        self._t_first_s: float | None = None

    def open(self) -> None:
        if self.read_timeout_s is None:
            self._frames = iter(self._make_frames())
        else:
            self._ahead = ReadAhead(self._make_frames(), name=f"walkaid-{self.name.split()[0]}-decode")

    def _pull(self, timeout_s: float | None = None) -> TimedImage | None:
        """The next frame; None when none is ready yet (or at the end, which sets ``finished``)."""
        if self._ahead is None:
            item = next(self._frames, None)
            self.finished = item is None
            return item
        item = self._ahead.get(self.read_timeout_s if timeout_s is None else timeout_s)
        if item is ReadAhead.NOT_YET:
            self.problem = "the file's decoder is stalled"
            return None
        self.problem = None
        if item is ReadAhead.END:
            self.finished = True
            return None
        return item

    def read(self, not_before_s: float | None = None, timeout_s: float = 0.0) -> Frame | None:
        if self._frames is None and self._ahead is None:
            raise RuntimeError(f"{self.name}: read before open")
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        if self._origin_s is None:  # the first read (the loop's first tick time) is the walk's start
            self._origin_s = self.clock.now() if not_before_s is None else min(not_before_s, self.clock.now())
        elapsed_s = self.clock.now() - self._origin_s
        newest: TimedImage | None = None
        while not self.finished:
            if self._peek is None:
                try:
                    self._peek = self._pull()
                except Exception as exc:
                    if newest is None:
                        raise
                    self._error = exc  # the frame before the bad one is still this read's
                    break
                if self._peek is None:
                    break
                if self._t_first_s is None:
                    self._t_first_s = self._peek.t_s
            if self._peek.t_s - self._t_first_s > elapsed_s + self.TOLERANCE_S:
                break
            newest, self._peek = self._peek, None
        if newest is None:
            return None
        capture_time_s = self._origin_s + (newest.t_s - self._t_first_s)
        return Frame(newest.image_bgr, capture_time_s, newest.index, newest.t_s)

    def reopen(self, problem: str) -> None:
        """Nothing: a file or walk stays as it is (the loop calls its frozen frames lost, as a camera's)."""

    def close(self) -> None:
        if self._ahead is not None:
            self._ahead.close()
            self._ahead = None
        close = getattr(self._frames, "close", None)
        if close is not None:
            close()
        self._frames = None


class FileSource(PacedSource):
    """A file played in real time (on the loop's clock) as if it were the camera.

    Decoded on a helper thread: opening must give the first frame within ``open_timeout_s``
    and each read waits at most ``read_timeout_s``, so a pipe that never (or no longer)
    delivers is a refusal at start-up or a camera loss, never a hang.
    """

    def __init__(self, name: str, path: str | Path, frames: Callable[[], Iterable[TimedImage]], clock: Clock,
                 open_timeout_s: float = 5.0, read_timeout_s: float | None = 0.02):
        super().__init__(name, frames, clock, read_timeout_s=read_timeout_s)
        self.path = Path(path)
        self.open_timeout_s = open_timeout_s

    def open(self) -> None:
        super().open()
        self._peek = self._pull(self.open_timeout_s)  # fail now, with one line, if it cannot be read
        if self._peek is None:
            self.close()
            if self.finished:
                raise UserError(f"{self.path}: no frames in it")
            raise UserError(f"{self.path}: no frame within {self.open_timeout_s:g} s (camera.open_timeout_s): "
                            "a pipe or device that never delivers?")
        self._t_first_s = self._peek.t_s


class VideoFileSource(FileSource):
    """A video file (or a pipe) played as if it were the camera."""

    def __init__(self, path: str | Path, clock: Clock, open_timeout_s: float = 5.0, read_timeout_s: float | None = 0.02):
        super().__init__(f"video {path}", path, lambda: video_frames(path), clock, open_timeout_s, read_timeout_s)


class ImageFolderSource(FileSource):
    """A folder of images played as if it were the camera, ``fps`` apart (in the order their names number them: frame2 before frame10)."""

    def __init__(self, path: str | Path, clock: Clock, fps: float = IMAGE_FOLDER_FPS, open_timeout_s: float = 5.0,
                 read_timeout_s: float | None = 0.02):
        super().__init__(f"images {path}", path, lambda: image_frames(path, fps), clock, open_timeout_s, read_timeout_s)


class WalkSource(PacedSource):
    """A recorded or simulated walk (``walkaid.data.walk``), paced by its frame times."""

    def __init__(self, path: str | Path, clock: Clock):
        from walkaid.data.walk import open_walk

        self.walk = open_walk(path)
        super().__init__(
            f"walk {path}",
            lambda: (TimedImage(f.index, f.t_s, f.image_bgr) for f in self.walk.frames()),
            clock,
        )
