"""Recorded walks: the folder format of one walk, and reading it (:func:`open_walk`); walk_writer.py writes them.

The folder (docs/architecture.md, "Recorded walk")::

    walk.yaml        format "walkaid-walk/1", fps, size, layout, camera model, height, source, building
    video.mp4        the frames (or frames/000000.png ...); stereo = left|right side by side
    telemetry.csv    frame,t_s,speed_mps,yaw_rate_rps        one row per frame, t strictly increasing
    labels.csv       frame,t_s,label,source,probability      optional; t_s is the frame's own (telemetry.csv, 0.01 s)
    truth.csv        frame,t_s,traversable,hazard_id,hazard_type,hazard_distance_m,hazard_bearing_deg,corridor_distance_m
    depth.npy        optional float16 (N, H, W), metres along the ray
    hazards.csv      start_s,end_s,what   optional: a caregiver's hazard spans, read as the truth
                     where there is no truth.csv (walkaid.data.hazard_spans)

The reader validates everything it can cheaply (file presence, counts, time order,
labels) and raises :class:`~walkaid.errors.UserError` naming the file; problems found only
while decoding (a truncated video) are raised from :meth:`Walk.frames`.
"""

from __future__ import annotations

import csv
import logging
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterator, Literal

import numpy as np

from walkaid.data.hazard_spans import HAZARDS_FILE, read_hazard_spans, spans_truth
from walkaid.errors import UserError
from walkaid.threads import open_video

log = logging.getLogger(__name__)

WALK_FORMAT = "walkaid-walk/1"
META_FILE = "walk.yaml"
TELEMETRY_FILE = "telemetry.csv"
LABELS_FILE = "labels.csv"
TRUTH_FILE = "truth.csv"
DEPTH_FILE = "depth.npy"
LABEL_TIME_TOLERANCE_S = 0.01  # a label's t_s and its frame's in telemetry.csv agree to this
MP4_FILE = "video.mp4"
FRAMES_DIR = "frames"
FRAME_PATTERN = "%06d.png"
# Image-sequence walks: lossless PNG, or JPEG where encoding time matters (live recording).
FRAME_PATTERNS = {"png": FRAME_PATTERN, "jpg": "%06d.jpg"}

TELEMETRY_COLUMNS = ("frame", "t_s", "speed_mps", "yaw_rate_rps")
LABEL_COLUMNS = ("frame", "t_s", "label", "source", "probability")
TRUTH_COLUMNS = (
    "frame", "t_s", "traversable", "hazard_id", "hazard_type", "hazard_distance_m", "hazard_bearing_deg",
    "corridor_distance_m",
)
# truth.csv before the warning horizon (walkaid 0.1 walks): no corridor_distance_m column.
TRUTH_COLUMNS_V1 = TRUTH_COLUMNS[:-1]
LABEL_SOURCES = ("hand", "auto", "model")

TELEMETRY_DTYPE = np.dtype([("frame", np.int32), ("t_s", np.float64), ("speed_mps", np.float64), ("yaw_rate_rps", np.float64)])
LABEL_DTYPE = np.dtype([("frame", np.int32), ("t_s", np.float64), ("label", np.int8), ("source", "U5"), ("probability", np.float64)])
TRUTH_DTYPE = np.dtype([
    ("frame", np.int32), ("t_s", np.float64), ("traversable", np.int8), ("hazard_id", "U64"),
    ("hazard_type", "U64"), ("hazard_distance_m", np.float64), ("hazard_bearing_deg", np.float64),
    ("corridor_distance_m", np.float64),
])


# --------------------------------------------------------------------------- metadata


@dataclass
class CameraModel:
    """The lens model and intrinsics, in the pixels of one lens image.

    For ``stereo-sbs`` walks each lens image is one half of the frame (left|right) and these
    values describe both halves. ``None`` = the lens image's centre / half its shorter side.
    """

    model: str = "equidistant"
    fov_deg: float = 180.0
    cx_px: float | None = None
    cy_px: float | None = None
    radius_px: float | None = None


@dataclass
class WalkMeta:
    """What ``walk.yaml`` holds. ``width_px`` / ``height_px`` are the whole frame's size."""

    fps: float
    width_px: int
    height_px: int
    layout: Literal["mono", "stereo-sbs"] = "mono"
    camera: CameraModel = field(default_factory=CameraModel)
    camera_height_m: float = 1.0
    source: str = ""
    building: str = ""
    # Written by the writer: the frame container and, on close, the final frame count.
    video: str = MP4_FILE
    frames: int | None = None

    def to_dict(self) -> dict:
        return {"format": WALK_FORMAT, **asdict(self)}

    @classmethod
    def from_dict(cls, data: dict, where: str) -> "WalkMeta":
        """Validate a parsed ``walk.yaml``; ``where`` names the file in errors."""
        if not isinstance(data, dict):
            raise UserError(f"{where}: not a walk description (expected a mapping with format: {WALK_FORMAT})")
        if data.get("format") != WALK_FORMAT:
            raise UserError(f"{where}: format is {data.get('format')!r}; this walkaid reads {WALK_FORMAT!r}")
        body = {k: v for k, v in data.items() if k != "format"}
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(body) - known)
        if unknown:
            raise UserError(f"{where}: unknown keys {unknown} (allowed: {sorted(known)})")
        camera = body.pop("camera", None) or {}
        if not isinstance(camera, dict):
            raise UserError(f"{where}: camera must be a mapping of {list(CameraModel.__dataclass_fields__)}")
        cam_unknown = sorted(set(camera) - set(CameraModel.__dataclass_fields__))
        if cam_unknown:
            raise UserError(f"{where}: unknown camera keys {cam_unknown} (allowed: {list(CameraModel.__dataclass_fields__)})")
        for key in ("fps", "width_px", "height_px"):
            if key not in body:
                raise UserError(f"{where}: missing {key}")
        numbers = {"fps": body.get("fps"), "camera_height_m": body.get("camera_height_m", 1.0),
                   **{f"camera.{k}": camera.get(k) for k in ("fov_deg", "cx_px", "cy_px", "radius_px") if camera.get(k) is not None}}
        for key, value in numbers.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise UserError(f"{where}: {key} must be a number, got {value!r}")
        try:
            meta = cls(camera=CameraModel(**camera), **body)
            meta.fps = float(meta.fps)
            meta.width_px, meta.height_px = int(meta.width_px), int(meta.height_px)
        except (TypeError, ValueError) as exc:
            raise UserError(f"{where}: bad value: {exc}") from None
        meta.validate(where)
        return meta

    def validate(self, where: str = "walk meta") -> None:
        if not (self.fps > 0 and math.isfinite(self.fps)):
            raise UserError(f"{where}: fps must be > 0, got {self.fps}")
        if self.width_px < 1 or self.height_px < 1:
            raise UserError(f"{where}: width_px and height_px must be >= 1, got {self.width_px}x{self.height_px}")
        if self.layout not in ("mono", "stereo-sbs"):
            raise UserError(f"{where}: layout must be mono or stereo-sbs, got {self.layout!r}")
        if self.layout == "stereo-sbs" and self.width_px % 2:
            raise UserError(f"{where}: a stereo-sbs frame needs an even width, got {self.width_px}")
        if not (isinstance(self.camera_height_m, (int, float)) and 0.2 <= self.camera_height_m <= 2.5):
            raise UserError(f"{where}: camera_height_m must be from 0.2 to 2.5 (metres above the floor), got {self.camera_height_m!r}")
        cam = self.camera
        if cam.model != "equidistant" or cam.fov_deg != 180:
            raise UserError(f"{where}: camera must be model equidistant with fov_deg 180 (the only lens walkaid models), "
                            f"got {cam.model!r} with {cam.fov_deg!r}")
        lens_w = self.width_px // 2 if self.layout == "stereo-sbs" else self.width_px
        for key, value, limit in (("cx_px", cam.cx_px, lens_w), ("cy_px", cam.cy_px, self.height_px)):
            if value is not None and not (isinstance(value, (int, float)) and 0 <= value <= limit):
                raise UserError(f"{where}: camera.{key} must lie in the lens image, from 0 to {limit} px, got {value!r}")
        if cam.radius_px is not None and not (isinstance(cam.radius_px, (int, float)) and 0 < cam.radius_px <= max(lens_w, self.height_px)):
            raise UserError(f"{where}: camera.radius_px must be above 0 and at most {max(lens_w, self.height_px)} px "
                            f"(the lens image's longer side), got {cam.radius_px!r}")
        allowed = [MP4_FILE] + [f"{FRAMES_DIR}/{pattern}" for pattern in FRAME_PATTERNS.values()]
        if self.video not in allowed:
            raise UserError(f"{where}: video must be one of {', '.join(allowed)}, got {self.video!r}")

    @property
    def frame_pattern(self) -> str:
        """The file name pattern of an image-sequence walk (e.g. ``%06d.png``)."""
        return self.video.split("/", 1)[1]


@dataclass
class TruthRow:
    """Simulator ground truth for one frame; hazard fields are None when no hazard is ahead.

    ``hazard_bearing_deg`` > 0 means the hazard is to the walker's LEFT, < 0 to the right.
    ``corridor_distance_m``: how far ahead the nearest thing in the walking corridor is (then it
    is the hazard named), None when the corridor is free as far as the simulator looks.
    """

    traversable: bool
    hazard_id: str | None = None
    hazard_type: str | None = None
    hazard_distance_m: float | None = None
    hazard_bearing_deg: float | None = None
    corridor_distance_m: float | None = None


@dataclass
class LabelRow:
    """One row of ``labels.csv``: ``label`` 1 traversable / 0 not; ``source`` hand|auto|model."""

    frame: int
    t_s: float
    label: int
    source: str
    probability: float | None = None


@dataclass
class Frame:
    """One decoded frame: ``image_bgr`` is uint8 (H, W, 3), OpenCV BGR."""

    index: int
    t_s: float
    image_bgr: np.ndarray


# --------------------------------------------------------------------------- reading


def _read_csv(path: Path, columns: tuple[str, ...], older: tuple[str, ...] | None = None) -> list[list[str]]:
    """The rows of a CSV file whose header is ``columns`` (or ``older``: rows padded with "" to ``columns``)."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror})") from None
    except (UnicodeDecodeError, csv.Error):
        raise UserError(f"{path}: not a CSV text file") from None
    header = tuple(c.strip() for c in rows[0]) if rows else ()
    if header != columns and not (older and header == older):
        got = ",".join(rows[0]) if rows else "an empty file"
        raise UserError(f"{path}: header must be {','.join(columns)}, got {got}")
    body = [r for r in rows[1:] if r]
    for i, row in enumerate(body):
        if len(row) != len(header):
            raise UserError(f"{path}:{i + 2}: expected {len(header)} columns ({','.join(header)}), got {len(row)}")
    return [row + [""] * (len(columns) - len(header)) for row in body]


def _number(text: str, path: Path, line: int, column: str, empty_ok: bool = False) -> float:
    if text.strip() == "" and empty_ok:
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise UserError(f"{path}:{line}: {column} must be a number, got {text!r}") from None


def _frame(text: str, path: Path, line: int) -> int:
    """A frame number: a whole number from 0 (int32, as the arrays hold it)."""
    value = _number(text, path, line, "frame")
    if not (math.isfinite(value) and value == int(value) and 0 <= value <= np.iinfo(np.int32).max):
        raise UserError(f"{path}:{line}: frame must be a whole number, 0 or more, got {text.strip()!r}")
    return int(value)


def _check_frames_and_time(path: Path, frames: np.ndarray, t_s: np.ndarray, expect_all: bool) -> None:
    """Frames 0..N-1 in order (or, for labels, any existing frames) and t strictly increasing."""
    if expect_all and not np.array_equal(frames, np.arange(len(frames))):
        bad = int(np.flatnonzero(frames != np.arange(len(frames)))[0])
        raise UserError(f"{path}:{bad + 2}: frame {frames[bad]} where {bad} was expected (one row per frame, in order)")
    if not np.all(np.isfinite(t_s)):
        bad = int(np.flatnonzero(~np.isfinite(t_s))[0])
        raise UserError(f"{path}:{bad + 2}: t_s is not finite")
    steps = np.diff(t_s)
    if np.any(steps <= 0):
        bad = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise UserError(f"{path}:{bad + 2}: time goes backwards or repeats (t_s {t_s[bad - 1]} then {t_s[bad]})")


def read_telemetry(path: Path) -> np.ndarray:
    """``telemetry.csv`` → structured array with TELEMETRY_DTYPE, validated."""
    body = _read_csv(path, TELEMETRY_COLUMNS)
    out = np.zeros(len(body), TELEMETRY_DTYPE)
    for i, row in enumerate(body):
        for j, name in enumerate(TELEMETRY_COLUMNS):
            out[name][i] = _frame(row[j], path, i + 2) if name == "frame" else _number(row[j], path, i + 2, name)
    _check_frames_and_time(path, out["frame"], out["t_s"], expect_all=True)
    for name, bad, allowed in (("speed_mps", ~(np.isnan(out["speed_mps"]) | ((out["speed_mps"] >= 0) & np.isfinite(out["speed_mps"]))),
                                "0 or more (m/s), or nan where unknown"),
                               ("yaw_rate_rps", np.isinf(out["yaw_rate_rps"]), "finite (rad/s), or nan where unknown")):
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise UserError(f"{path}:{i + 2}: {name} must be {allowed}, got {float(out[name][i]):g}")
    return out


def read_labels(path: Path, n_frames: int | None = None) -> np.ndarray:
    """``labels.csv`` → structured array with LABEL_DTYPE (probability NaN when empty)."""
    body = _read_csv(path, LABEL_COLUMNS)
    out = np.zeros(len(body), LABEL_DTYPE)
    for i, row in enumerate(body):
        line = i + 2
        frame = _frame(row[0], path, line)
        t_s = _number(row[1], path, line, "t_s")
        if not math.isfinite(t_s):
            raise UserError(f"{path}:{line}: t_s must be a finite number of seconds, got {row[1].strip()!r}")
        label = _number(row[2], path, line, "label")
        if label not in (0, 1):
            raise UserError(f"{path}:{line}: label must be 1 (traversable) or 0 (not), got {row[2]!r}")
        source = row[3].strip()
        if source not in LABEL_SOURCES:
            raise UserError(f"{path}:{line}: source must be one of {'|'.join(LABEL_SOURCES)}, got {source!r}")
        if n_frames is not None and not 0 <= frame < n_frames:
            raise UserError(f"{path}:{line}: label for frame {frame}, but the walk has frames 0..{n_frames - 1}")
        probability = _number(row[4], path, line, "probability", empty_ok=True)
        if not (math.isnan(probability) and row[4].strip() == "") and not 0 <= probability <= 1:
            raise UserError(f"{path}:{line}: probability must be 0 to 1, or empty, got {row[4].strip()!r}")
        out[i] = (frame, t_s, int(label), source, probability)
    order = np.argsort(out["frame"], kind="stable")
    out = out[order]
    if len(out) and np.any(np.diff(out["frame"]) == 0):
        dup = int(out["frame"][np.flatnonzero(np.diff(out["frame"]) == 0)[0]])
        raise UserError(f"{path}: frame {dup} is labelled twice (one label per frame)")
    return out


def read_truth(path: Path) -> np.ndarray:
    """``truth.csv`` → structured array with TRUTH_DTYPE (NaN / "" where no hazard is ahead)."""
    body = _read_csv(path, TRUTH_COLUMNS, older=TRUTH_COLUMNS_V1)
    out = np.zeros(len(body), TRUTH_DTYPE)
    for i, row in enumerate(body):
        line = i + 2
        traversable = _number(row[2], path, line, "traversable")
        if traversable not in (0, 1):
            raise UserError(f"{path}:{line}: traversable must be 1 or 0, got {row[2]!r}")
        out[i] = (_frame(row[0], path, line), _number(row[1], path, line, "t_s"), int(traversable),
                  row[3], row[4], _number(row[5], path, line, "hazard_distance_m", empty_ok=True),
                  _number(row[6], path, line, "hazard_bearing_deg", empty_ok=True),
                  _number(row[7], path, line, "corridor_distance_m", empty_ok=True))
    _check_frames_and_time(path, out["frame"], out["t_s"], expect_all=True)
    return out


class Walk:
    """A validated recorded walk. Use :func:`open_walk` to get one.

    ``telemetry``: structured array (frame, t_s, speed_mps, yaw_rate_rps), one row per frame.
    ``labels``: structured array (frame, t_s, label, source, probability), sorted by frame;
    empty when there is no labels.csv. ``truth``: structured array per TRUTH_COLUMNS, or None;
    ``truth_source`` says where it came from: "simulator" (truth.csv), "caregiver" (hazards.csv,
    :mod:`walkaid.data.hazard_spans`) or None.
    """

    def __init__(self, path: Path, meta: WalkMeta, telemetry: np.ndarray, labels: np.ndarray, truth: np.ndarray | None,
                 truth_source: str | None = None):
        self.path = path
        self.meta = meta
        self.telemetry = telemetry
        self.labels = labels
        self.truth = truth
        self.truth_source = truth_source if truth is not None else None

    def __len__(self) -> int:
        return len(self.telemetry)

    def __repr__(self) -> str:
        return f"Walk({str(self.path)!r}, frames={len(self)}, building={self.meta.building!r})"

    @property
    def has_depth(self) -> bool:
        return (self.path / DEPTH_FILE).exists()

    def depth(self) -> np.ndarray:
        """depth.npy memory-mapped: float16 (N, H, W) metres along the ray."""
        path = self.path / DEPTH_FILE
        try:
            depth = np.load(path, mmap_mode="r")
        except (OSError, ValueError, EOFError) as exc:
            raise UserError(f"{path}: {npy_problem(path, exc)}") from None
        expected = (len(self), self.meta.height_px, self.meta.width_px)
        if depth.shape[0] < len(self) or depth.shape[1:] != expected[1:]:
            raise UserError(f"{path}: shape {depth.shape}, expected {expected}")
        return depth[: len(self)]

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """Decode frames ``start..stop-1`` one at a time (never the whole video in memory).

        Raises UserError naming the video if it ends early or a frame cannot be decoded.
        """
        import cv2

        stop = len(self) if stop is None else min(stop, len(self))
        t_s = self.telemetry["t_s"]
        shape = (self.meta.height_px, self.meta.width_px, 3)
        if self.meta.video == MP4_FILE:
            path = self.path / MP4_FILE
            capture = open_video(path)
            if not capture.isOpened():
                raise UserError(f"{path}: cannot open the video (truncated or not a video)")
            try:
                for index in range(start):  # decode-and-skip: seeking in mp4 is not frame-exact
                    if not capture.grab():
                        raise UserError(f"{path}: video ends after {index} of {len(self)} frames (truncated?)")
                for index in range(start, stop):
                    ok, image = capture.read()
                    if not ok or image is None:
                        raise UserError(f"{path}: video ends after {index} of {len(self)} frames (truncated?)")
                    if image.shape != shape:
                        raise UserError(f"{path}: frame {index} is {image.shape}, walk.yaml says {shape}")
                    yield Frame(index, float(t_s[index]), image)
            finally:
                capture.release()
        else:
            for index in range(start, stop):
                path = self.path / FRAMES_DIR / (self.meta.frame_pattern % index)
                image = cv2.imread(str(path), cv2.IMREAD_COLOR)
                if image is None:
                    raise UserError(f"{path}: missing or unreadable frame image")
                if image.shape != shape:
                    raise UserError(f"{path}: frame is {image.shape}, walk.yaml says {shape}")
                yield Frame(index, float(t_s[index]), image)


def _video_frame_count(walk_dir: Path, meta: WalkMeta) -> int:
    """How many frames the video container holds (mp4 metadata or the PNG files present)."""
    if meta.video == MP4_FILE:
        import cv2

        path = walk_dir / MP4_FILE
        if not path.exists():
            raise UserError(f"{path}: missing (walk.yaml says the frames are in {MP4_FILE})")
        capture = open_video(path)
        try:
            if not capture.isOpened():
                raise UserError(f"{path}: cannot open the video (truncated or not a video)")
            count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
            width, height = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        finally:
            capture.release()
        if (width, height) != (meta.width_px, meta.height_px):
            raise UserError(f"{path}: video is {width}x{height}, walk.yaml says {meta.width_px}x{meta.height_px}")
        return count
    folder = walk_dir / FRAMES_DIR
    if not folder.is_dir():
        raise UserError(f"{folder}: missing (walk.yaml says the frames are in {meta.video})")
    count = 0
    while (folder / (meta.frame_pattern % count)).exists():
        count += 1
    return count


def read_meta(walk_dir: str | Path) -> WalkMeta:
    """Read and validate only ``walk.yaml`` (cheap: for listing walks and their buildings)."""
    walk_dir = Path(walk_dir)
    path = walk_dir / META_FILE
    if not walk_dir.is_dir():
        raise UserError(f"{walk_dir}: a file, not a walk folder (a recorded walk is a folder with walk.yaml)"
                        if walk_dir.exists() else f"{walk_dir}: no such walk folder")
    if not path.exists():
        raise UserError(f"{path}: missing (a recorded walk needs walk.yaml)")
    from walkaid.configbase import read_yaml

    try:
        text = path.read_bytes()
    except OSError:
        raise UserError(f"{path}: cannot read as text") from None
    data, _ = read_yaml(text, str(path), None, "walk.yaml")  # as a config is read: a key given twice is refused
    return WalkMeta.from_dict(data, str(path))


def open_walk(path: str | Path, allow_incomplete: bool = False) -> Walk:
    """Open and validate a recorded walk folder; raises UserError naming the file on problems.

    A walk whose writer never closed (no frame count in walk.yaml) is refused unless
    ``allow_incomplete``, which reads the prefix that every file agrees on.
    """
    if not str(path).strip():  # Path("") is the current folder
        raise UserError(f"{str(path)!r}: empty, not a walk folder's path")
    walk_dir = Path(path)
    meta = read_meta(walk_dir)
    telemetry_path = walk_dir / TELEMETRY_FILE
    if not telemetry_path.exists():
        raise UserError(f"{telemetry_path}: missing (a recorded walk needs telemetry.csv)")
    telemetry = read_telemetry(telemetry_path)
    truth = read_truth(walk_dir / TRUTH_FILE) if (walk_dir / TRUTH_FILE).exists() else None
    video_count = _video_frame_count(walk_dir, meta)
    video_name = walk_dir / (MP4_FILE if meta.video == MP4_FILE else FRAMES_DIR)
    if meta.frames is None:
        if not allow_incomplete:
            raise UserError(
                f"{walk_dir / META_FILE}: no frame count: the walk was cut short (stopped or crashed before it was "
                f"finished); `walkaid replay {walk_dir}` plays the frames it holds; simulate or record it again to use it here"
            )
        n = min([len(telemetry), video_count] + ([len(truth)] if truth is not None else []))
        telemetry = telemetry[:n]
        truth = truth[:n] if truth is not None else None
        meta.frames = n
    else:
        n = meta.frames
        if len(telemetry) != n:
            raise UserError(f"{telemetry_path}: {len(telemetry)} rows, but walk.yaml says {n} frames (one row per frame)")
        if video_count != n:
            present = video_count if meta.video == MP4_FILE else sum(
                (video_name / (meta.frame_pattern % i)).exists() for i in range(n))
            if present > video_count:  # a frame missing from the middle of the folder: name it
                raise UserError(f"{video_name / (meta.frame_pattern % video_count)}: missing, and walk.yaml and "
                                f"telemetry.csv say {n} frames ({present} of them are there)")
            raise UserError(f"{video_name}: {video_count} frames, but walk.yaml and telemetry.csv say {n} (truncated?)")
        if truth is not None and len(truth) != n:
            raise UserError(f"{walk_dir / TRUTH_FILE}: {len(truth)} rows, but the walk has {n} frames")
    if truth is not None and not np.allclose(truth["t_s"], telemetry["t_s"]):
        raise UserError(f"{walk_dir / TRUTH_FILE}: t_s differs from telemetry.csv")
    truth_source = "simulator" if truth is not None else None
    if truth is not None and (walk_dir / HAZARDS_FILE).exists():
        log.warning("%s: ignored, the walk has the simulator's %s", walk_dir / HAZARDS_FILE, TRUTH_FILE)
    if truth is None and (walk_dir / HAZARDS_FILE).exists():
        end_s = float(telemetry["t_s"][-1]) if len(telemetry) else 0.0
        truth = spans_truth(read_hazard_spans(walk_dir / HAZARDS_FILE, end_s), telemetry["frame"], telemetry["t_s"], TRUTH_DTYPE,
                            source=walk_dir / HAZARDS_FILE)
        truth_source = "caregiver"
    labels_path = walk_dir / LABELS_FILE
    labels = read_labels(labels_path, n) if labels_path.exists() else np.zeros(0, LABEL_DTYPE)
    if len(labels):
        off = np.abs(labels["t_s"] - telemetry["t_s"][labels["frame"]]) > LABEL_TIME_TOLERANCE_S
        if off.any():
            k = int(np.flatnonzero(off)[0])
            frame = int(labels["frame"][k])
            raise UserError(f"{labels_path}: the label of frame {frame} says t_s {labels['t_s'][k]:g}, but frame {frame} "
                            f"is at {telemetry['t_s'][frame]:g} s (telemetry.csv): a label for another walk or recording?")
    return Walk(walk_dir, meta, telemetry, labels, truth, truth_source)  # depth.npy is checked by what reads it


def npy_problem(path: Path, exc: BaseException) -> str:
    """Why np.load refused ``path``, in one line (numpy says "allow_pickle" of any file without its header,
    which invites loading it unsafely)."""
    try:
        with open(path, "rb") as f:
            magic = f.read(6)
    except OSError:
        magic = b""
    if magic != b"\x93NUMPY":
        return "not a .npy file (no NumPy header: empty, damaged or another format)"
    return f"not a readable .npy ({str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__})"


def labels_to_rows(labels: np.ndarray) -> list[LabelRow]:
    """A LABEL_DTYPE array (``Walk.labels``) as LabelRow objects."""
    return [
        LabelRow(int(r["frame"]), float(r["t_s"]), int(r["label"]), str(r["source"]),
                 None if math.isnan(r["probability"]) else float(r["probability"]))
        for r in labels
    ]
