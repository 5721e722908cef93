"""Writing recorded walks: :class:`WalkWriter` frame by frame, and :func:`write_labels` into a walk.

The folder is walkaid.data.walk's (docs/architecture.md, "Recorded walk"). The writer appends
and flushes every CSV row as it goes and keeps ``depth.npy``'s header current, so a crash
leaves a readable prefix of them and of frames written as images (``walkaid run --record``'s
JPEGs, ``--png``); ``walk.yaml`` gets the final frame count on close. An mp4 (``walkaid
simulate``'s default) is readable only once closed: a process killed outright (SIGKILL, a power
cut) leaves none of its frames, while Ctrl-C and SIGTERM close it first.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import asdict
from pathlib import Path
from typing import Iterable, Literal

import numpy as np
import yaml

from walkaid.data.walk import (
    DEPTH_FILE, FRAME_PATTERNS, FRAMES_DIR, LABEL_COLUMNS, LABEL_SOURCES, LABELS_FILE, META_FILE, MP4_FILE,
    TELEMETRY_COLUMNS, TELEMETRY_FILE, TRUTH_COLUMNS, TRUTH_FILE, CameraModel, LabelRow, TruthRow, WalkMeta, read_meta,
)
from walkaid.errors import UserError
from walkaid.outdir import atomic_file, atomic_write_text, make_dir, require_empty_dir

JPEG_QUALITY = 92
# A depth.npy header of fixed length, rewritten in place after each frame (see _DepthAppender).
_DEPTH_HEADER_BYTES = 128


def _fmt(value: float | None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return repr(float(value))


def _write_meta(path: Path, meta: WalkMeta) -> None:
    atomic_write_text(path, yaml.safe_dump(meta.to_dict(), sort_keys=False))


class _DepthAppender:
    """Appends float16 (H, W) maps to a .npy whose fixed-size header always states the rows written."""

    def __init__(self, path: Path, shape_hw: tuple[int, int]):
        self.path = path
        self.shape_hw = shape_hw
        self.count = 0
        self.file = open(path, "wb")
        self._write_header()

    def _write_header(self) -> None:
        h, w = self.shape_hw
        text = f"{{'descr': '<f2', 'fortran_order': False, 'shape': ({self.count}, {h}, {w}), }}"
        prefix = b"\x93NUMPY\x01\x00"
        room = _DEPTH_HEADER_BYTES - len(prefix) - 2
        body = text.ljust(room - 1).encode("latin1") + b"\n"
        self.file.seek(0)
        self.file.write(prefix + len(body).to_bytes(2, "little") + body)

    def add(self, depth_m: np.ndarray) -> None:
        depth = np.asarray(depth_m, dtype="<f2")
        if depth.shape != self.shape_hw:
            raise ValueError(f"depth must be {self.shape_hw}, got {depth.shape}")
        self.file.seek(0, os.SEEK_END)
        self.file.write(np.ascontiguousarray(depth).tobytes())
        self.count += 1
        self._write_header()
        self.file.flush()

    def close(self) -> None:
        self.file.close()


class WalkWriter:
    """Write a recorded walk frame by frame (a context manager).

    ``video="mp4"`` encodes ``video.mp4`` with OpenCV (mp4v, lossy, small); ``video="png"``
    writes a lossless ``frames/%06d.png`` sequence and ``video="jpg"`` a ``frames/%06d.jpg`` one
    (about 10x faster to encode than PNG, for live recording). ``out_dir`` must not exist or be empty:
    nothing already written is ever overwritten.
    """

    def __init__(self, out_dir: str | Path, meta: WalkMeta, video: Literal["mp4", "png", "jpg"] = "mp4"):
        import cv2  # heavy; only writers and readers need it

        self._cv2 = cv2
        self.dir = Path(out_dir)
        require_empty_dir(self.dir, "a walk is never written over")
        if video not in ("mp4", *FRAME_PATTERNS):
            raise UserError(f"video must be mp4, png or jpg, got {video!r}")
        make_dir(self.dir, flag="walk folder")
        self.meta = WalkMeta(**{**asdict(meta), "camera": CameraModel(**asdict(meta.camera))})
        self.meta.video = MP4_FILE if video == "mp4" else f"{FRAMES_DIR}/{FRAME_PATTERNS[video]}"
        self._image_params = (
            [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY] if video == "jpg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
        )
        self.meta.frames = None  # unknown until close: marks a walk whose writer did not finish
        self.meta.validate(str(self.dir / META_FILE))
        _write_meta(self.dir / META_FILE, self.meta)
        self.count = 0
        self._last_t_s = -math.inf
        self._video = None
        if video == "mp4":
            size = (self.meta.width_px, self.meta.height_px)
            self._video = cv2.VideoWriter(str(self.dir / MP4_FILE), cv2.VideoWriter_fourcc(*"mp4v"), self.meta.fps, size)
            if not self._video.isOpened():
                raise UserError(f"{self.dir / MP4_FILE}: OpenCV cannot write mp4 here; use video='png'")
        else:
            (self.dir / FRAMES_DIR).mkdir()
        self._telemetry = open(self.dir / TELEMETRY_FILE, "w", newline="")
        self._telemetry_csv = csv.writer(self._telemetry)
        self._telemetry_csv.writerow(TELEMETRY_COLUMNS)
        self._truth = None
        self._truth_csv = None
        self._depth: _DepthAppender | None = None
        self._closed = False

    def add(
        self,
        frame_bgr: np.ndarray,
        *,
        t_s: float,
        speed_mps: float,
        yaw_rate_rps: float,
        truth: TruthRow | None = None,
        depth: np.ndarray | None = None,
    ) -> int:
        """Append one frame (uint8 (H, W, 3) BGR) and its telemetry; returns its frame index.

        ``truth`` and ``depth`` (float16-able (H, W) metres) are all-or-none: give them for every
        frame of the walk or for none.
        """
        if self._closed:
            raise RuntimeError("WalkWriter is closed")
        image = np.asarray(frame_bgr)
        expected = (self.meta.height_px, self.meta.width_px, 3)
        if image.shape != expected or image.dtype != np.uint8:
            raise ValueError(f"frame must be uint8 {expected}, got {image.dtype} {image.shape}")
        if not t_s > self._last_t_s:
            raise ValueError(f"t_s must increase: frame {self.count} has t_s={t_s} after {self._last_t_s}")
        if (truth is None) != (self._truth is None) and self.count > 0:
            raise ValueError("truth must be given for every frame or for none")
        if (depth is None) != (self._depth is None) and self.count > 0:
            raise ValueError("depth must be given for every frame or for none")
        index = self.count
        if self._video is not None:
            self._video.write(np.ascontiguousarray(image))
        else:
            path = self.dir / FRAMES_DIR / (self.meta.frame_pattern % index)
            if not self._cv2.imwrite(str(path), image, self._image_params):
                raise UserError(f"{path}: cannot write the frame")
        if depth is not None:
            if self._depth is None:
                self._depth = _DepthAppender(self.dir / DEPTH_FILE, (self.meta.height_px, self.meta.width_px))
            self._depth.add(depth)
        if truth is not None:
            if self._truth is None:
                self._truth = open(self.dir / TRUTH_FILE, "w", newline="")
                self._truth_csv = csv.writer(self._truth)
                self._truth_csv.writerow(TRUTH_COLUMNS)
            self._truth_csv.writerow([
                index, repr(float(t_s)), int(bool(truth.traversable)), truth.hazard_id or "",
                truth.hazard_type or "", _fmt(truth.hazard_distance_m), _fmt(truth.hazard_bearing_deg),
                _fmt(truth.corridor_distance_m),
            ])
            self._truth.flush()
        self._telemetry_csv.writerow([index, repr(float(t_s)), repr(float(speed_mps)), repr(float(yaw_rate_rps))])
        self._telemetry.flush()
        self._last_t_s = t_s
        self.count += 1
        return index

    def close(self) -> None:
        """Finish the video and CSVs, then record the final frame count in walk.yaml."""
        if self._closed:
            return
        self._release()
        self.meta.frames = self.count
        _write_meta(self.dir / META_FILE, self.meta)

    def _release(self) -> None:
        self._closed = True
        if self._video is not None:
            self._video.release()
        self._telemetry.close()
        if self._truth is not None:
            self._truth.close()
        if self._depth is not None:
            self._depth.close()

    def __enter__(self) -> "WalkWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            # Leave walk.yaml without a frame count: the walk reads as unfinished, its prefix intact.
            self._release()


def write_labels(walk_dir: str | Path, rows: Iterable[LabelRow]) -> Path:
    """Replace ``labels.csv`` with ``rows`` (sorted by frame), atomically; returns its path.

    Rows are checked against the walk's frame count before anything is written.
    """
    walk_dir = Path(walk_dir)
    meta = read_meta(walk_dir)
    n = meta.frames
    rows = sorted(rows, key=lambda r: r.frame)
    path = walk_dir / LABELS_FILE
    seen: set[int] = set()
    for row in rows:
        if row.label not in (0, 1) or row.source not in LABEL_SOURCES:
            raise UserError(f"{path}: bad label row {row} (label 1/0, source {'|'.join(LABEL_SOURCES)})")
        if n is not None and not 0 <= row.frame < n:
            raise UserError(f"{path}: label for frame {row.frame}, but the walk has frames 0..{n - 1}")
        if row.frame in seen:
            raise UserError(f"{path}: frame {row.frame} is labelled twice (one label per frame)")
        seen.add(row.frame)
    try:
        with atomic_file(path) as tmp, open(tmp, "w", newline="") as f:
            out = csv.writer(f)
            out.writerow(LABEL_COLUMNS)
            for row in rows:
                out.writerow([int(row.frame), repr(float(row.t_s)), int(row.label), row.source, _fmt(row.probability)])
    except OSError as exc:
        raise UserError(f"{path}: cannot write it ({exc.strerror}); labels are written into the walk folder, "
                        "so it must be writable (copy the walk somewhere writable)") from None
    return path
