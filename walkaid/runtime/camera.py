"""The live camera: a frame source read by a grabber thread that no driver call can hang.

:class:`CameraSource` keeps only the newest frame, decodes it only when the loop asks, and
reopens the device with backoff when a read fails or the loop finds its frames frozen.
Opening and releasing run under a time limit on a helper thread (:func:`within`), and a
grabber stuck in the driver is left behind and replaced. :func:`make_source` is the source
``camera.device`` names: this camera, or a file or walk played as if it were one (the
clock-paced sources of :mod:`walkaid.runtime.sources`).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Callable, Protocol

import numpy as np

from walkaid.errors import UserError
from walkaid.runtime.clock import Clock
from walkaid.runtime.inputs import input_kind
from walkaid.runtime.sources import Frame, FrameSource, ImageFolderSource, VideoFileSource, WalkSource

log = logging.getLogger(__name__)


def within(seconds: float, function: Callable[[], Any], what: str, late: Callable[[Any], None] | None = None):
    """``(True, function())`` run on a helper thread, or ``(False, None)`` when it takes over ``seconds``.

    A driver call that never returns (a camera that blocks) is left behind on its daemon
    thread; ``late(result)`` cleans up if it returns after all. The wait is interruptible
    (Ctrl-C and SIGTERM handlers run while the main thread waits here).
    """
    result: dict[str, Any] = {}
    timed_out = threading.Event()

    def run() -> None:
        try:
            result["value"] = function()
        except BaseException as exc:  # re-raised in the caller's thread
            result["error"] = exc
        if timed_out.is_set() and late is not None and "value" in result:
            late(result["value"])

    thread = threading.Thread(target=run, name=f"walkaid-{what}", daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        timed_out.set()
        return False, None
    if "error" in result:
        raise result["error"]
    return True, result.get("value")


def _release_quietly(capture: Capture) -> None:
    try:
        capture.release()
    except Exception as exc:
        log.debug("camera release failed: %s", exc)


class Capture(Protocol):
    """The part of ``cv2.VideoCapture`` the camera source uses (fakes implement this)."""

    def isOpened(self) -> bool: ...
    def grab(self) -> bool: ...
    def retrieve(self) -> tuple[bool, Any]: ...
    def release(self) -> None: ...


def opencv_opener(device: int | str, width_px: int, height_px: int, fps: float) -> Capture:
    """Open an OpenCV camera by index or path with the requested resolution and rate."""
    import cv2

    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # our own message is clearer
    capture = cv2.VideoCapture(device)
    if capture.isOpened():
        capture.set(cv2.CAP_PROP_FRAME_WIDTH, width_px)
        capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height_px)
        capture.set(cv2.CAP_PROP_FPS, fps)
        capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
    return capture


class CameraSource:
    """A camera read by a grabber thread that keeps only the newest frame.

    The thread ``grab()``s every frame (so the driver's queue never holds stale ones) but
    decodes (``retrieve()``) only when the loop asks, which keeps CPU low. A failed read
    releases the device and reopens it with exponential backoff (``reconnect_min_s`` doubling
    up to ``reconnect_max_s``), as does :meth:`reopen`: the loop calls it when the frames are
    frozen (OpenCV can keep returning the last frame after an unplug), a judgement the camera
    leaves to the loop (:class:`~walkaid.runtime.faults.FrozenDetector`), so that every source,
    live or replayed, is judged by one rule.

    No driver call can hang the aid: opening (and releasing) runs under ``open_timeout_s``
    on a helper thread, and a grabber stuck in one ``grab()`` for ``open_timeout_s`` is left
    behind and replaced by a fresh one that reopens the device.
    """

    def __init__(
        self,
        device: int | str,
        clock: Clock,
        *,
        width_px: int = 1920,
        height_px: int = 960,
        fps: float = 15.0,
        reconnect_min_s: float = 0.5,
        reconnect_max_s: float = 5.0,
        open_timeout_s: float = 5.0,
        opener: Callable[..., Capture] = opencv_opener,
    ):
        self.name = f"camera {device}"
        self.device = device
        self.clock = clock
        self.fps = fps
        self.reconnect_min_s = reconnect_min_s
        self.reconnect_max_s = reconnect_max_s
        self.open_timeout_s = open_timeout_s
        self._open_capture = lambda: opener(device, width_px, height_px, fps)
        self.problem: str | None = None
        self.lost = False
        self.finished = False
        self.reconnects = 0
        self._capture: Capture | None = None
        self._lock = threading.Lock()
        self._frame_ready = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._generation = 0
        self._call_since_s: float | None = None  # monotonic start of the grabber's current driver call
        self._want_not_before_s: float | None = None
        self._newest: Frame | None = None
        self._returned_index = -1
        self._index = 0
        self._reopen_for: str | None = None  # the problem the loop asked a reopen for, until the grabber acts

    # -- the loop's side

    def open(self) -> None:
        capture = self._try_open()
        if capture is None:
            raise UserError(
                f"{self.name}: cannot open the camera ({self.problem}); set camera.device to a working "
                "index, /dev/videoN path or video file"
            )
        self._capture = capture
        self._start_grabber()
        if self.read(timeout_s=self.open_timeout_s) is None:
            self.close()
            raise UserError(f"{self.name}: the camera opened but gave no frame within {self.open_timeout_s:g} s")

    def read(self, not_before_s: float | None = None, timeout_s: float = 0.0) -> Frame | None:
        not_before_s = float("-inf") if not_before_s is None else not_before_s
        self._replace_stuck_grabber()

        def fresh() -> bool:
            frame = self._newest
            return frame is not None and frame.index > self._returned_index and frame.capture_time_s >= not_before_s

        with self._lock:
            if not fresh():
                self._want_not_before_s = not_before_s  # the grabber decodes the next frame for us
                if timeout_s > 0:
                    self._frame_ready.wait_for(lambda: fresh() or self._stop.is_set(), timeout=timeout_s)
            frame = self._newest  # on timeout: an older frame not handed out yet, if any
            if frame is None or frame.index <= self._returned_index:
                return None
            self._returned_index = frame.index
            return frame

    def reopen(self, problem: str) -> None:
        """Lost with ``problem`` until a frame comes from the device, released and opened again by the
        grabber (with the backoff of a failed read); ignored while the grabber is already reopening."""
        with self._lock:
            self._reopen_for = problem

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            self._frame_ready.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        if self._thread is None or not self._thread.is_alive():  # else the stuck grabber still holds it
            self._release()

    def _start_grabber(self) -> None:
        self._generation += 1
        self._call_since_s = None
        self._thread = threading.Thread(target=self._run, args=(self._generation,), name="walkaid-camera", daemon=True)
        self._thread.start()

    def _replace_stuck_grabber(self) -> None:
        if self._stop.is_set():
            return
        if self._thread is not None and not self._thread.is_alive():  # _run guards itself; this is the last line
            log.error("%s: the frame grabber stopped; starting a new one", self.name)
            self._capture = None
            self._start_grabber()
            return
        since_s = self._call_since_s
        if since_s is None:
            return
        stuck_s = time.monotonic() - since_s
        if stuck_s > self.open_timeout_s:
            log.error("%s: a read has not returned for %.1f s; leaving it and reopening the camera", self.name, stuck_s)
            self.problem, self.lost = f"read stuck for {stuck_s:.0f} s", True
            self._capture = None  # the stuck thread keeps (and releases, if it ever returns) its capture
            self._start_grabber()

    # -- the grabber thread

    def _try_open(self) -> Capture | None:
        try:
            opened, capture = within(self.open_timeout_s, self._open_capture, "camera-open", late=_release_quietly)
        except Exception as exc:  # a driver error is one more failed attempt
            self.problem = f"open failed: {exc}"
            return None
        if not opened:
            self.problem = f"opening took over {self.open_timeout_s:g} s (a device that never answers?)"
            return None
        if not capture.isOpened():
            self.problem = "device not available"
            capture.release()
            return None
        return capture

    def _release(self) -> None:
        capture, self._capture = self._capture, None
        if capture is not None and not within(self.open_timeout_s, lambda: _release_quietly(capture), "camera-release")[0]:
            log.warning("%s: releasing the camera took over %g s; left behind", self.name, self.open_timeout_s)

    def _driver_call(self, call: Callable[[], Any]) -> Any:
        """A grab or retrieve, timed so that :meth:`read` can replace a grabber stuck in it."""
        self._call_since_s = time.monotonic()
        try:
            return call()
        finally:
            self._call_since_s = None

    def _run(self, generation: int) -> None:
        try:
            self._grab_frames(generation)
        except Exception as exc:  # a bug or a driver's odd answer: a lost camera (read() starts a new grabber)
            log.exception("%s: the frame grabber failed", self.name)
            if generation == self._generation:  # let go of the device, so that the next grabber can open it
                self._fail(f"grabber failed: {type(exc).__name__}: {str(exc)[:120]}")
            self.lost = True

    def _grab_frames(self, generation: int) -> None:
        backoff_s = self.reconnect_min_s
        capture = None
        while not self._stop.is_set():
            if generation != self._generation:  # replaced while stuck in a driver call
                if capture is not None:
                    _release_quietly(capture)
                return
            with self._lock:
                reopen_for, self._reopen_for = self._reopen_for, None
            if reopen_for is not None and self._capture is not None:
                self._fail(reopen_for, lost=True)
            if self._capture is None:
                if self._stop.wait(backoff_s):
                    return
                backoff_s = min(self.reconnect_max_s, 2 * backoff_s)  # the next wait, unless good frames return
                self._capture = self._try_open()
                if self._capture is None:
                    log.debug("%s: reopen failed (%s); next try in %.1f s", self.name, self.problem, backoff_s)
                    continue
                self.reconnects += 1
                log.info("%s: reopened", self.name)
            capture = self._capture
            try:
                ok = self._driver_call(capture.grab)
            except Exception as exc:
                ok, self.problem = False, f"read failed: {exc}"
            if generation != self._generation:
                continue
            if not ok:
                self._fail(self.problem if self.problem and "read failed" in self.problem else "read failed")
                continue
            grabbed_s = self.clock.now()
            with self._lock:
                wanted = self._want_not_before_s is not None and grabbed_s >= self._want_not_before_s
            if wanted:
                self._deliver(grabbed_s)
            if self._capture is not None and not self.lost:
                backoff_s = self.reconnect_min_s

    def _deliver(self, grabbed_s: float) -> None:
        try:
            ok, image = self._driver_call(self._capture.retrieve)
        except Exception:
            ok, image = False, None
        if not ok or not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or 0 in image.shape:
            self._fail("decode failed" if not ok or image is None else f"a malformed frame (shape {getattr(image, 'shape', None)})")
            return
        with self._lock:
            self._newest = Frame(image, grabbed_s, self._index)
            self._index += 1
            self._want_not_before_s = None
            self.problem, self.lost = None, False
            self._frame_ready.notify_all()

    def _fail(self, problem: str, lost: bool = False) -> None:
        if self.problem != problem:
            log.warning("%s: %s; reconnecting", self.name, problem)
        self.problem = problem
        self.lost = self.lost or lost
        self._release()


def make_source(camera_config, clock: Clock, opener: Callable[..., Capture] = opencv_opener) -> FrameSource:
    """The source ``camera.device`` names (:func:`walkaid.runtime.inputs.input_kind`): a camera
    (index, device or stream URL), a recorded walk, a video file or a folder of images."""
    device = camera_config.device
    try:
        kind = input_kind(device)
    except UserError as exc:
        raise UserError(f"camera {exc}") from None
    if kind == "walk":
        return WalkSource(device, clock)
    if kind == "video":
        return VideoFileSource(device, clock, open_timeout_s=camera_config.open_timeout_s)
    if kind == "images":
        return ImageFolderSource(device, clock, open_timeout_s=camera_config.open_timeout_s)
    return CameraSource(
        device,
        clock,
        width_px=camera_config.width_px,
        height_px=camera_config.height_px,
        fps=camera_config.fps,
        reconnect_min_s=camera_config.reconnect_min_s,
        reconnect_max_s=camera_config.reconnect_max_s,
        open_timeout_s=camera_config.open_timeout_s,
        opener=opener,
    )
