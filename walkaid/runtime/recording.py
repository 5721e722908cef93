"""``walkaid run --record DIR``: save the walk as it happens, in the recorded-walk format.

A loop observer that hands each frame (with its capture time, p, state and the sound
played) to a writer thread through a bounded queue: the loop never waits for the disk.
When the queue is full the frame is dropped and counted. The writer uses
:class:`walkaid.data.walk_writer.WalkWriter` with JPEG frames (every file complete once written, so
a crash leaves a readable walk up to the last frame; JPEG encodes about ten times faster than PNG) and adds two files of its own as it
goes, flushed per row:

- ``labels.csv`` (the walk format): ``source=model``, ``label`` = p >= 0.5, ``probability`` = p;
- ``sounds.csv``: ``frame,t_s,state,p,sound,pan,fault`` for every frame and every sound.

Times are seconds since the first recorded frame was captured. A disk error (full disk)
stops the recording with one log line; the warnings go on. The writer thread runs at the
lowest CPU priority: if encoding falls behind on a slow laptop it records fewer frames
than the loop sees (the rest are dropped and counted) rather than slowing the warnings.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from walkaid.errors import UserError
from walkaid.metrics import called_traversable
from walkaid.outdir import check_writable_dir, make_dir, require_empty_dir

log = logging.getLogger(__name__)

SOUNDS_FILE = "sounds.csv"
SOUNDS_COLUMNS = ("frame", "t_s", "state", "p", "sound", "pan", "fault")


@dataclass(frozen=True)
class _StopSound:
    """The fault sound played as the run stops, shaped as a tick's record for :meth:`WalkRecorder._write`."""

    t_s: float
    fault: str
    frame: None = None
    capture_time_s: None = None
    state: str = ""
    p: None = None
    sound: str = "fault"
    pan: float = 0.0
_STOP = object()


def _num(value: float | None, digits: int = 6) -> str:
    return "" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def check_record_dir(out_dir: str | Path) -> Path:
    """``--record DIR``: missing or empty, and a folder that can be made and written (one line if not)."""
    require_empty_dir(out_dir, "a walk is never written over", flag="--record")
    return check_writable_dir(out_dir, flag="--record")


class WalkRecorder:
    """Loop observer; ``close()`` finishes the walk (writes its frame count)."""

    def __init__(
        self,
        out_dir: str | Path,
        *,
        fps: float,
        queue_frames: int = 30,
        fisheye_config=None,
        model_layout: str = "mono",
        source: str = "walkaid run",
        image_format: str = "jpg",
    ):
        self.out_dir = Path(out_dir)
        check_record_dir(self.out_dir)
        make_dir(self.out_dir, flag="--record")  # now, not as a log line once the walk has begun
        self.fps = fps
        self.image_format = image_format  # "jpg" (fast) or "png" (lossless)
        self.fisheye_config = fisheye_config
        self.model_layout = model_layout  # "stereo-sbs": the model reads both halves of each frame
        self.source = source
        self.dropped_frames = 0
        self.recorded_frames = 0
        self.stopped_reason: str | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=queue_frames)
        self._origin_s: float | None = None
        self._last_t_s = -math.inf
        self._writer = None
        self._labels = self._sounds = None
        self._thread = threading.Thread(target=self._run, name="walkaid-recorder", daemon=True)
        self._thread.start()

    # -- the loop's side (never blocks)

    def note_stop_sound(self, t_s: float, why: str) -> None:
        """The fault sound the run plays as it stops, after its last tick (loop time ``t_s``): a row of sounds.csv too."""
        self(_StopSound(t_s=t_s, fault=why))

    def __call__(self, record) -> None:
        if self.stopped_reason is not None or (record.frame is None and record.sound is None):
            return
        if self._origin_s is None:
            self._origin_s = record.capture_time_s if record.capture_time_s is not None else record.t_s
        try:
            self._queue.put_nowait(record)
        except queue.Full:
            if record.frame is not None:
                self.dropped_frames += 1
                if self.dropped_frames == 1 or self.dropped_frames % 100 == 0:
                    log.warning("recording: the disk is too slow, %d frame(s) dropped so far", self.dropped_frames)

    def close(self, timeout_s: float = 30.0) -> None:
        """Write what is queued, then finish the walk files."""
        deadline = time.monotonic() + timeout_s
        while self._thread.is_alive():
            try:
                self._queue.put(_STOP, timeout=0.1)
                break
            except queue.Full:
                if time.monotonic() > deadline:
                    break
        self._thread.join(timeout=max(0.1, deadline - time.monotonic()))
        if self._thread.is_alive():  # the storage stalls: what is still queued is lost, and the walk unfinished
            lost = sum(1 for item in list(self._queue.queue) if item is not _STOP)
            self.dropped_frames += lost
            log.error("recording %s: the storage did not finish within %.0f s: %d queued frame(s) lost, and the walk "
                      "is unfinished (`walkaid replay %s` replays the frames it kept)", self.out_dir, timeout_s, lost, self.out_dir)
        if self.recorded_frames or self.dropped_frames:
            log.info("recording %s: %d frames, %d dropped%s", self.out_dir, self.recorded_frames, self.dropped_frames,
                     f", stopped early: {self.stopped_reason}" if self.stopped_reason else "")

    # -- the writer thread

    def _run(self) -> None:
        try:  # encoding frames must never take CPU from the warnings
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        except (AttributeError, OSError):
            pass
        try:
            while True:
                record = self._queue.get()
                if record is _STOP:
                    break
                if self.stopped_reason is None:
                    try:
                        self._write(record)
                    except (OSError, ValueError, UserError) as exc:
                        self.stopped_reason = getattr(exc, "strerror", None) or str(exc)
                        log.error("recording to %s stopped: %s (the warnings go on)", self.out_dir, self.stopped_reason)
                    except Exception as exc:  # a defect (an encoder error, a bug): said so, not "the disk is too slow"
                        self.stopped_reason = f"{type(exc).__name__}: {exc}"
                        log.exception("recording to %s stopped: %s (the warnings go on)", self.out_dir, self.stopped_reason)
        finally:
            self._finish()

    def _open(self, frame) -> None:
        from walkaid.data.fisheye import camera_for_fisheye
        from walkaid.data.walk import LABEL_COLUMNS, LABELS_FILE, CameraModel, WalkMeta
        from walkaid.data.walk_writer import WalkWriter

        height, width = frame.image_bgr.shape[:2]
        circle, layout = camera_for_fisheye(self.fisheye_config, (height, width), self.model_layout)  # the circle as read, defaults too
        meta = WalkMeta(fps=self.fps, width_px=width, height_px=height, layout=layout, camera=CameraModel(**circle),
                        source=f"{self.source} {time.strftime('%Y-%m-%d %H:%M:%S')}")
        self._writer = WalkWriter(self.out_dir, meta, video=self.image_format)
        self._labels = open(self.out_dir / LABELS_FILE, "w", newline="")
        self._labels_csv = csv.writer(self._labels)
        self._labels_csv.writerow(LABEL_COLUMNS)
        self._sounds = open(self.out_dir / SOUNDS_FILE, "w", newline="")
        self._sounds_csv = csv.writer(self._sounds)
        self._sounds_csv.writerow(SOUNDS_COLUMNS)

    def _write(self, record) -> None:
        if self._writer is None:
            if record.frame is None:
                return  # a sound before the first frame: nothing to attach it to yet
            self._open(record.frame)
        frame_index = ""
        t_s = (record.capture_time_s if record.capture_time_s is not None else record.t_s) - self._origin_s
        if record.frame is not None:
            if t_s <= self._last_t_s:  # walk time must increase strictly
                return
            self._last_t_s = t_s
            frame_index = self._writer.add(record.frame.image_bgr, t_s=t_s, speed_mps=math.nan, yaw_rate_rps=math.nan)
            self.recorded_frames += 1
            if record.p is not None:
                self._labels_csv.writerow([frame_index, repr(float(t_s)), int(called_traversable(record.p)), "model", _num(record.p)])
                self._labels.flush()
        self._sounds_csv.writerow([frame_index, _num(t_s), record.state, _num(record.p), record.sound or "",
                                   _num(record.pan, 3) if record.sound else "", record.fault or ""])
        self._sounds.flush()

    def _finish(self) -> None:
        for f in (self._labels, self._sounds):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass
        if self._writer is not None:
            try:
                self._writer.close()
            except (OSError, UserError) as exc:
                log.error("recording %s: cannot finish the walk: %s", self.out_dir, exc)
