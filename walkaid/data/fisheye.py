"""Fisheye preprocessing: one implementation for training, replay and live use.

A camera frame (OpenCV BGR uint8 (H, W, 3)) becomes the network's input:

1. pick the lens image (the whole frame, or the left / right half of a dual-fisheye frame),
2. crop the square around the fisheye circle (centre and radius from :class:`FisheyeConfig`),
3. rotate the view, resize to S x S and black out everything outside the circle,
4. RGB, and for the network ``float32 (C, S, S)`` in ``[-1, 1]``.

Steps 2-3 are one ``cv2.remap`` with maps computed once in :class:`Preprocessor`. A
:class:`View` narrower than the lens, or pitched down, gives the network a view of the walking
area instead of the whole hemisphere: an equidistant view of ``fov_deg`` whose axis points
``pitch_deg`` below the lens axis (the lens is taken as a 180-degree equidistant fisheye). The
view belongs to the model (its file records it), not to the camera. When the
circle is much larger than S, each output pixel is sampled 2x2 times and box-averaged, which
tames aliasing of thin structures at a fraction of a full ``INTER_AREA`` resize's cost.
``stereo-sbs`` frames (left|right side by side) give 6 channels: left RGB, then right RGB.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from walkaid.config import FisheyeConfig
from walkaid.errors import UserError

log = logging.getLogger(__name__)


# Sample each output pixel this many times per axis (then box-average) when the circle is
# much larger than the output; 2 keeps a 1920x960 frame under 2 ms (3 would not).
_MAX_SUPERSAMPLE = 2


VIEW_FOV_RANGE_DEG = (10.0, 180.0)
VIEW_PITCH_RANGE_DEG = (-60.0, 80.0)


@dataclass(frozen=True)
class View:
    """What part of the fisheye the network sees: ``fov_deg`` across, its axis ``pitch_deg`` below the lens'."""

    fov_deg: float = 180.0
    pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        if not (VIEW_FOV_RANGE_DEG[0] <= self.fov_deg <= VIEW_FOV_RANGE_DEG[1]
                and VIEW_PITCH_RANGE_DEG[0] <= self.pitch_deg <= VIEW_PITCH_RANGE_DEG[1]):
            raise UserError(f"view must have fov_deg 10-180 and pitch_deg -60-80, got {self.fov_deg:g} and {self.pitch_deg:g}")

    @classmethod
    def from_flags(cls, fov_deg: float, pitch_deg: float) -> "View":
        """From ``--view-fov`` / ``--view-pitch``: a value out of range is one line naming its flag."""
        for flag, value, (low, high) in (("--view-fov", fov_deg, VIEW_FOV_RANGE_DEG), ("--view-pitch", pitch_deg, VIEW_PITCH_RANGE_DEG)):
            if not low <= value <= high:
                raise UserError(f"{flag} must be {low:g} to {high:g} degrees, got {value:g}")
        return cls(fov_deg, pitch_deg)

    @property
    def whole(self) -> bool:
        return self.fov_deg == 180.0 and self.pitch_deg == 0.0

    def describe(self) -> str:
        return "the whole lens" if self.whole else f"a {self.fov_deg:g}° view pitched {self.pitch_deg:g}° down"

    @classmethod
    def from_meta(cls, meta: dict | None) -> "View":
        """From a dataset's or model file's ``{"fov_deg": ..., "pitch_deg": ...}`` (None: the whole lens)."""
        return cls(**meta) if meta else cls()


def fisheye_for_camera(camera, layout: str, base: FisheyeConfig | None = None) -> FisheyeConfig:
    """The fisheye settings for frames recorded by ``camera``: the one rule for walks.

    ``camera`` is a walk's :class:`walkaid.data.walk.CameraModel` (its circle in one lens
    image's pixels, ``None`` where unknown). The circle the walk records wins over ``base``'s (a
    config's fisheye section, or the defaults), which fills in what the walk leaves unknown
    and gives rotation and masking. A mono walk's frame is one lens image, so its lens is
    ``single``; a ``stereo-sbs`` walk keeps ``base``'s lens (a mono model looks through one
    half). Used by ``dataset build``, ``replay`` and ``evaluate``; :func:`camera_for_fisheye`
    is its reverse, for ``walkaid run --record``.
    """
    cfg = base if base is not None else FisheyeConfig()
    circle = (("center_x_px", camera.cx_px), ("center_y_px", camera.cy_px), ("radius_px", camera.radius_px))
    updates: dict = {name: float(value) for name, value in circle if value is not None}
    if layout == "mono":
        updates["lens"] = "single"
    return cfg.model_copy(update=updates)


def config_for_walk(config, walk_meta, name: str):
    """``config`` with the fisheye settings of the walk's own camera (:func:`fisheye_for_camera`), as replay and
    ``walkaid run`` on a recorded walk read it; a lens or circle the config sets otherwise is said, once."""
    config = config.model_copy(deep=True)
    given = config.fisheye
    config.fisheye = fisheye_for_camera(walk_meta.camera, walk_meta.layout, given)
    overridden = [f"fisheye.{key} {getattr(given, key)} (the walk's: {getattr(config.fisheye, key)})"
                  for key in ("lens", "center_x_px", "center_y_px", "radius_px")
                  if key in given.model_fields_set and getattr(given, key) is not None  # null: the default, not a circle
                  and getattr(given, key) != getattr(config.fisheye, key)]
    if overridden:  # a caregiver trying another circle on a recorded walk would otherwise see no effect
        log.info("%s: read through the camera the walk records, not the config's %s", name, ", ".join(overridden))
    return config


def camera_for_fisheye(fisheye: FisheyeConfig | None, frame_shape: tuple[int, int] | None = None,
                       model_layout: str = "mono") -> tuple[dict, str]:
    """What a walk recorded through ``fisheye`` says of its camera: (CameraModel fields, layout).

    The reverse of :func:`fisheye_for_camera`: replaying the recording gives back the same
    circle, whatever config replays it. With ``frame_shape`` (H, W of the recorded frames) a
    circle the config leaves to its default is recorded as the one the frames were read through
    (:func:`lens_circle`), else as unknown. A dual-fisheye lens, or a stereo model
    (``model_layout`` ``stereo-sbs``: both halves), records the whole side-by-side frame
    (``stereo-sbs``) and the circle of one half; ``None`` (no settings) records an unknown circle
    on a mono frame.
    """
    if fisheye is None:
        return {}, "mono"
    layout = "mono" if fisheye.lens == "single" and model_layout == "mono" else "stereo-sbs"
    cx, cy, radius = fisheye.center_x_px, fisheye.center_y_px, fisheye.radius_px
    if frame_shape is not None:
        lens = fisheye.lens if layout == "mono" or fisheye.lens != "single" else "dual-left"
        _, _, lens_w, lens_h = lens_rect(lens, frame_shape)
        cx, cy, radius = lens_circle(fisheye, lens_w, lens_h)
    return {"cx_px": cx, "cy_px": cy, "radius_px": radius}, layout


def view_to_lens(xo: np.ndarray, yo: np.ndarray, view: View) -> tuple[np.ndarray, np.ndarray]:
    """Lens image positions (normalised: the circle is radius 1) of view positions (xo, yo) in [-1, 1].

    Both are equidistant fisheyes, y downwards: a view pixel at radius rho looks rho * fov / 2
    off the view's axis, which is pitched ``pitch_deg`` down from the lens axis.
    """
    angle = np.hypot(xo, yo) * math.radians(view.fov_deg) / 2
    azimuth = np.arctan2(yo, xo)
    x, y, z = np.sin(angle) * np.cos(azimuth), np.sin(angle) * np.sin(azimuth), np.cos(angle)
    p = math.radians(view.pitch_deg)
    y, z = y * math.cos(p) + z * math.sin(p), -y * math.sin(p) + z * math.cos(p)  # into the lens' frame
    off_axis = np.arccos(np.clip(z, -1.0, 1.0)) / (math.pi / 2)  # 1 at 90 degrees: the circle's edge
    heading = np.arctan2(y, x)
    return off_axis * np.cos(heading), off_axis * np.sin(heading)


@dataclass(frozen=True)
class _LensMaps:
    """Where one lens' output samples come from: cv2.convertMaps fixed-point maps into the frame."""

    map1: np.ndarray
    map2: np.ndarray
    supersample: int  # the maps give (S*k, S*k) samples, box-averaged down to (S, S)
    off_frame_share: float = 0.0  # of the samples within the view's and the lens' circle, those outside the lens image


STEREO_CHANNELS = 6  # a stereo pair's two RGB lens images, stacked (GONet+TS)


def frame_layout(channels: int) -> str:
    """How a frame holds what a model of ``channels`` input channels reads: a stereo pair side by side
    (``stereo-sbs``), else one lens (``mono``)."""
    return "stereo-sbs" if channels == STEREO_CHANNELS else "mono"


def model_lenses(lens: str, layout: str = "mono") -> tuple[str, ...]:
    """The lenses a model of this layout reads: ``lens`` for mono, both halves for stereo-sbs."""
    if layout == "mono":
        return (lens,)
    if layout == "stereo-sbs":
        return ("dual-left", "dual-right")
    raise UserError(f"layout must be mono or stereo-sbs, got {layout!r}")


def lens_rect(lens: str, frame_shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """(x0, y0, width, height) of the lens image inside a frame of shape (H, W)."""
    h, w = frame_shape
    if lens == "single":
        return 0, 0, w, h
    half = w // 2
    if lens == "dual-left":
        return 0, 0, half, h
    if lens == "dual-right":
        return half, 0, w - half, h
    raise UserError(f"fisheye.lens must be single, dual-left or dual-right, got {lens!r}")


def lens_circle(cfg: FisheyeConfig, lens_w: int, lens_h: int) -> tuple[float, float, float]:
    """The fisheye circle (centre x, centre y, radius; pixels in the lens image): the config's, else centred and
    touching the lens image's shorter sides."""
    cx = cfg.center_x_px if cfg.center_x_px is not None else (lens_w - 1) / 2
    cy = cfg.center_y_px if cfg.center_y_px is not None else (lens_h - 1) / 2
    return cx, cy, cfg.radius_px if cfg.radius_px is not None else min(lens_w, lens_h) / 2


def _build_lens_maps(cfg: FisheyeConfig, frame_shape: tuple[int, int], lens: str, size: int, view: View = View()) -> _LensMaps:
    lx, ly, lw, lh = lens_rect(lens, frame_shape)
    cx, cy, radius = lens_circle(cfg, lw, lh)
    if not (0 <= cx < lw and 0 <= cy < lh):
        pair = " (each half of a side-by-side stereo frame)" if lens.startswith("dual") else ""
        raise UserError(f"fisheye centre ({cx}, {cy}) lies outside the {lw}x{lh} lens image{pair}: fisheye.center_x_px "
                        f"must be 0 to {lw - 1} and center_y_px 0 to {lh - 1} for these frames")
    input_px_per_output_px = 2 * radius / size * view.fov_deg / 180.0
    k = int(min(_MAX_SUPERSAMPLE, max(1, math.floor(input_px_per_output_px))))
    n = size * k

    # Sample centres in [-1, 1], then the inverse of a visual counter-clockwise rotation.
    grid = (np.arange(n, dtype=np.float64) + 0.5) / n * 2 - 1
    xo, yo = np.meshgrid(grid, grid)  # (S*k, S*k) each; y grows downwards as in images
    xl, yl = (xo, yo) if view.whole else view_to_lens(xo, yo, view)
    theta = math.radians(cfg.rotation_deg)
    xr = xl * math.cos(theta) - yl * math.sin(theta)
    yr = xl * math.sin(theta) + yl * math.cos(theta)
    # Pixel centres are integers in OpenCV: the circle spans [c - r, c + r] around the centre.
    map_x = lx + cx + radius * xr  # frame pixels
    map_y = ly + cy + radius * yr
    black = (map_x < lx - 0.5) | (map_x > lx + lw - 0.5) | (map_y < ly - 0.5) | (map_y > ly + lh - 0.5)
    seen = (xo**2 + yo**2 <= 1.0) & (xl**2 + yl**2 <= 1.0)  # what a fisheye shows of the view
    off_frame_share = float(black[seen].mean()) if seen.any() else 0.0
    if cfg.mask_outside:
        black |= (xo**2 + yo**2 > 1.0) | (xl**2 + yl**2 > 1.0)  # outside the view's or the lens' circle
    # Never sample the other lens of a dual frame; remap's constant black border does the masking.
    map_x[black] = -10.0
    map_y[black] = -10.0
    map1, map2 = cv2.convertMaps(map_x.astype(np.float32), map_y.astype(np.float32), cv2.CV_16SC2)
    return _LensMaps(map1, map2, k, off_frame_share)


SURROUND_GREY = 48  # brighter than this (of 255), a pixel outside the fisheye's circle sees something
SURROUND_LIT_SHARE = 0.25  # real fisheye frames: 0%; rectilinear photos 41-100%; a dual-fisheye frame read as one lens: 40%
SURROUND_MARGIN = 1.06  # the surround begins this far out (times the radius): a circle a little off is no mismatch
SURROUND_FRAMES = 5  # the verdict is the median over a camera's first frames (one may be dark while exposure settles)
OFF_FRAME_SHARE = 0.25  # more of the view the model reads than this outside the frame: a circle set for other frames
SURROUND_SAMPLES_PX = 256  # every how-manieth pixel is looked at: about this many across the circle (a 4K frame in ms)


def surround_lit_share(frame_bgr: np.ndarray, cfg: FisheyeConfig, layout: Literal["mono", "stereo-sbs"] = "mono") -> float | None:
    """The share of the frame outside the configured fisheye circle (within the circle's square) that is lit,
    the largest of the lenses the model reads; None where the circle leaves no such surround in the frame.

    A fisheye sees nothing there: a lit surround means frames of another camera (a rectilinear one, a
    dual fisheye read as one lens, a circle set in the wrong place) than the model was trained on. The
    pixels are sampled on a grid about :data:`SURROUND_SAMPLES_PX` across, so a 4K frame costs milliseconds.
    """
    shares = []
    for lens in model_lenses(cfg.lens, layout):
        lx, ly, lw, lh = lens_rect(lens, frame_bgr.shape[:2])
        cx, cy, radius = lens_circle(cfg, lw, lh)
        # the circle's square, within the lens image, sampled about SURROUND_SAMPLES_PX across
        x0, x1 = max(0, math.floor(cx - radius)), min(lw, math.ceil(cx + radius) + 1)
        y0, y1 = max(0, math.floor(cy - radius)), min(lh, math.ceil(cy + radius) + 1)
        if x1 <= x0 or y1 <= y0:
            continue
        step = max(1, math.ceil(max(x1 - x0, y1 - y0) / SURROUND_SAMPLES_PX))
        sub = frame_bgr[ly + y0 : ly + y1 : step, lx + x0 : lx + x1 : step]
        gray = sub[..., :3].max(axis=2) if sub.ndim == 3 else sub  # BGRA: not the alpha
        dy = np.arange(y0, y1, step, dtype=np.float32)[:, None] - np.float32(cy)
        dx = np.arange(x0, x1, step, dtype=np.float32)[None, :] - np.float32(cx)
        surround = np.broadcast_to(dx * dx + dy * dy > (SURROUND_MARGIN * radius) ** 2, gray.shape)
        if surround.sum() * step * step >= 0.01 * lw * lh:
            shares.append(float((gray[surround] > SURROUND_GREY).mean()))
    return max(shares) if shares else None


def surround_words(shares: list[float | None], cfg: FisheyeConfig, layout: str = "mono") -> str | None:
    """Words for frames whose surround is lit (the median of their :func:`surround_lit_share`), or None."""
    known = [s for s in shares if s is not None]
    if not known or float(np.median(known)) <= SURROUND_LIT_SHARE:
        return None
    lens_hint = ("" if layout != "mono" else "? a dual fisheye with fisheye.lens: single" if cfg.lens == "single"
                 else f"? a single fisheye with fisheye.lens: {cfg.lens}")
    return (f"{float(np.median(known)):.0%} of the frame outside the fisheye circle is lit, where a fisheye sees "
            f"nothing: not frames of the 180-degree fisheye the model reads (a rectilinear camera{lens_hint}?), or "
            f"fisheye.center_x_px / center_y_px / radius_px do not place its circle (walkaid dataset find-circle IMAGE "
            f"measures them)")


def off_frame_words(share: float, cfg: FisheyeConfig) -> str | None:
    """Words for a configured circle (and the model's view of it) that lies largely outside the frame
    (:attr:`Preprocessor.off_frame_share` over :data:`OFF_FRAME_SHARE`), or None."""
    if share <= OFF_FRAME_SHARE:
        return None
    set_ = {name: value for name, value in (("center_x_px", cfg.center_x_px), ("center_y_px", cfg.center_y_px),
                                            ("radius_px", cfg.radius_px)) if value is not None}
    told = ", ".join(f"fisheye.{name} {value:g}" for name, value in set_.items()) or "the default circle"
    return (f"{share:.0%} of the fisheye view the model reads lies outside the frame ({told}) and is read as black, "
            f"where the model learnt from whole circles")


def fisheye_view(frame_bgr: np.ndarray, cfg: FisheyeConfig, layout: str = "mono") -> np.ndarray:
    """The frame as the configured fisheye would show it: black outside the circle of each lens the model reads
    (a test card for the benches), in place."""
    keep = np.zeros(frame_bgr.shape[:2], bool)
    for lens in model_lenses(cfg.lens, layout):
        lx, ly, lw, lh = lens_rect(lens, frame_bgr.shape[:2])
        cx, cy, radius = lens_circle(cfg, lw, lh)
        dy = np.arange(lh, dtype=np.float32)[:, None] - np.float32(cy)
        dx = np.arange(lw, dtype=np.float32)[None, :] - np.float32(cx)
        keep[ly : ly + lh, lx : lx + lw] |= dx * dx + dy * dy <= radius * radius
    frame_bgr[~keep] = 0
    return frame_bgr


class Preprocessor:
    """Camera frame → network input, with the remap maps computed once for one frame shape.

    ``layout="mono"`` uses the lens ``cfg.lens`` names and gives 3 channels; ``"stereo-sbs"``
    treats each half of the frame as one lens (``cfg.lens`` is not used; centre and radius are
    per half) and gives 6 channels, left RGB then right RGB.
    """

    def __init__(
        self,
        cfg: FisheyeConfig,
        frame_shape: tuple[int, int],
        size: int = 128,
        layout: Literal["mono", "stereo-sbs"] = "mono",
        view: View = View(),
    ):
        if size < 8:
            raise UserError(f"preprocessing size must be >= 8 px, got {size}")
        self.cfg = cfg
        self.frame_shape = (int(frame_shape[0]), int(frame_shape[1]))
        self.size = size
        self.layout = layout
        self.view = view
        self._lenses = [_build_lens_maps(cfg, self.frame_shape, lens, size, view) for lens in model_lenses(cfg.lens, layout)]

    @property
    def channels(self) -> int:
        return 3 * len(self._lenses)

    @property
    def off_frame_share(self) -> float:
        """The share of the fisheye view the model reads that lies outside the frame (read as black), the
        largest of its lenses: 0 where the configured circle and view lie within the frame."""
        return max(lens.off_frame_share for lens in self._lenses)

    def _lens_rgb(self, frame_bgr: np.ndarray, lens: _LensMaps) -> np.ndarray:
        out = cv2.remap(frame_bgr, lens.map1, lens.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if lens.supersample > 1:  # (S*k, S*k, 3) -> (S, S, 3), integer box average
            out = cv2.resize(out, (self.size, self.size), interpolation=cv2.INTER_AREA)
        return cv2.cvtColor(out, cv2.COLOR_BGR2RGB)  # (S, S, 3)

    def to_uint8(self, frame_bgr: np.ndarray) -> np.ndarray:
        """uint8 (S, S, C) RGB; C = 3 (mono) or 6 (stereo: left RGB, right RGB)."""
        if frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
            has = ("1 channel (grey)" if frame_bgr.ndim == 2 else f"{frame_bgr.shape[2]} channels" if frame_bgr.ndim == 3
                   else f"the shape {frame_bgr.shape}")
            raise UserError(f"frame has {has}; the model reads colour frames of 3 channels (BGR)")
        if frame_bgr.dtype != np.uint8:
            raise UserError(f"frame is {frame_bgr.dtype}; the model reads 8-bit frames (uint8, 0-255 per channel)")
        if frame_bgr.shape[:2] != self.frame_shape:
            raise UserError(
                f"frame is {frame_bgr.shape}, the preprocessor was built for "
                f"{self.frame_shape[0]}x{self.frame_shape[1]}x3 (camera resolution changed?)"
            )
        parts = [self._lens_rgb(frame_bgr, lens) for lens in self._lenses]
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=2)

    def to_tensor_input(self, frame_bgr: np.ndarray) -> np.ndarray:
        """float32 (C, S, S) in [-1, 1], RGB (stereo: left RGB then right RGB)."""
        return uint8_to_input(self.to_uint8(frame_bgr))

    def to_depth(self, depth_m: np.ndarray) -> np.ndarray:
        """float32 (S, S) metres from an (H, W) depth map, through the same crop; 0 where masked."""
        if self.layout != "mono":
            raise UserError("depth is only defined for mono walks (the RGB-D baseline)")
        if depth_m.shape != self.frame_shape:
            raise UserError(f"depth map is {depth_m.shape}, frames are {self.frame_shape}")
        lens = self._lenses[0]
        out = cv2.remap(np.asarray(depth_m, np.float32), lens.map1, lens.map2, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if lens.supersample > 1:
            out = cv2.resize(out, (self.size, self.size), interpolation=cv2.INTER_AREA)
        return out

    def to_stereo_input(self, frame_bgr: np.ndarray) -> np.ndarray:
        """float32 (6, S, S) in [-1, 1] for a stereo-sbs frame (a Preprocessor built with that layout)."""
        if self.layout != "stereo-sbs":
            raise UserError("to_stereo_input needs Preprocessor(..., layout='stereo-sbs')")
        return self.to_tensor_input(frame_bgr)


NORMALISATION = "rgb/127.5-1"  # what uint8_to_input does, as a model file's metadata names it


def check_model_preprocessing(preprocessing: dict | None, fisheye: FisheyeConfig, model_name: str) -> None:
    """Refuse, in one line naming both, a config whose preprocessing differs from the model file's.

    The model file decides the size and the view; the config decides the camera's lens (its
    circle, rotation, which half of a dual lens), which may differ from the training camera's.
    What must agree is what the network learnt to read: the colour order and scaling, and
    whether everything outside the fisheye circle was blacked out.
    """
    if not preprocessing:
        return  # files from before walkaid recorded it
    normalisation = preprocessing.get("normalisation", NORMALISATION)
    if normalisation != NORMALISATION or preprocessing.get("color", "RGB") != "RGB":
        raise UserError(f"{model_name} expects {preprocessing.get('color')} input scaled {normalisation}, but this walkaid "
                        f"feeds RGB scaled {NORMALISATION} (use a model exported by this version)")
    trained = (preprocessing.get("fisheye") or {}).get("mask_outside")
    if trained is not None and bool(trained) != fisheye.mask_outside:
        raise UserError(f"{model_name} was trained on frames with mask_outside: {str(bool(trained)).lower()}, but the "
                        f"config's fisheye.mask_outside is {str(fisheye.mask_outside).lower()} (set it to "
                        f"{str(bool(trained)).lower()}, or use a model trained the other way)")


INPUT_SCALE = float(np.float32(2 / 255))  # uint8 v -> v * INPUT_SCALE - 1, in float32: the network's [-1, 1]


def uint8_to_input(images: np.ndarray) -> np.ndarray:
    """uint8 (..., S, S, C) RGB → float32 (..., C, S, S) in [-1, 1] (dataset images → network input)."""
    x = np.moveaxis(np.asarray(images), -1, -3).astype(np.float32)
    return x * np.float32(INPUT_SCALE) - np.float32(1)


def uint8_tensor_to_input(images):
    """The same for a torch uint8 tensor already (..., C, S, S): float32, bit for bit :func:`uint8_to_input`'s."""
    import torch

    if images.dtype != torch.uint8:  # a float tensor would be scaled in place, twice over
        raise TypeError(f"expected uint8 images, got {images.dtype}")
    return images.float().mul_(INPUT_SCALE).sub_(1.0)


def resize_area(image: np.ndarray, size: int) -> np.ndarray:
    """One uint8 (S', S', C) image resized (area) to (size, size, C); C may be 6 (a stereo pair, resized per
    camera: OpenCV resizes at most 4 channels at a time)."""
    import cv2

    if image.shape[0] == image.shape[1] == size:
        return image
    parts = [cv2.resize(np.ascontiguousarray(image[..., c : c + 3]), (size, size), interpolation=cv2.INTER_AREA)
             for c in range(0, image.shape[-1], 3)]
    return np.concatenate([p.reshape(size, size, -1) for p in parts], axis=-1)


ON_HULL_SHARE = 0.015  # an outline pixel this near its hull (times the region's radius) is on the circle's edge
CORNER_FIT_RESIDUAL_PX = 1.5  # a circle clipped to the corners fits its arcs this well (rms); a photo's dark corners do not


def find_fisheye_circle(frame_bgr: np.ndarray, threshold: int | None = None) -> tuple[float, float, float]:
    """Find the fisheye circle in a lens image: (cx_px, cy_px, radius_px).

    Thresholds away the dark surround, takes the largest bright region's convex hull and fits a
    circle (least squares) to its vertices that do not touch the image border (to the outline near
    the hull where the circle is clipped to the frame's corners), so a circle clipped by the frame or
    darkened at its rim is still found. ``threshold`` defaults to a
    level just above the surround's (the darkest 2% of pixels) noise.
    """
    gray = np.asarray(frame_bgr).max(axis=2) if frame_bgr.ndim == 3 else np.asarray(frame_bgr)
    h, w = gray.shape
    if threshold is None:
        dark = float(np.percentile(gray, 2))
        threshold = int(min(dark + 12, 60))
    binary = (gray > threshold).astype(np.uint8)
    binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    binary = cv2.morphologyEx(binary, cv2.MORPH_CLOSE, np.ones((9, 9), np.uint8))
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise UserError("no bright fisheye circle found (the whole image is dark)")
    contour = max(contours, key=cv2.contourArea)
    if cv2.contourArea(contour) < 0.05 * h * w:
        raise UserError("no fisheye circle found (the bright region covers under 5% of the image)")
    # The edge: the convex hull's vertices off the image border (a dark sector at the rim dents the outline,
    # not the hull). An arc clipped to the corners bends less than a pixel there and leaves the hull no
    # vertex of its own: then the outline's pixels that lie near the hull are the edge.
    hull = cv2.convexHull(contour)
    margin = 2

    def off_border(points: np.ndarray) -> np.ndarray:
        return points[(points[:, 0] > margin) & (points[:, 0] < w - 1 - margin) & (points[:, 1] > margin) & (points[:, 1] < h - 1 - margin)]

    no_edge = UserError("no fisheye circle edge inside the image: too little of it shows, the bright region reaching the "
                        "border all round (not a fisheye picture, or a circle larger than the frame: set fisheye.radius_px by hand)")
    inner = off_border(hull[:, 0, :].astype(np.float64))
    if len(inner) >= 8:
        return _fit_circle(inner)
    # Clipped to the corners, if anything: the outline near the hull is the edge, and the circle found must be one
    near_px = max(1.5, ON_HULL_SHARE * math.sqrt(cv2.contourArea(contour) / math.pi))  # the closing rounds a clipped arc's ends
    outline = contour[:, 0, :].astype(np.float64)
    inner = off_border(outline[[cv2.pointPolygonTest(hull, (float(x), float(y)), True) <= near_px for x, y in outline]])
    if len(inner) < 8:  # its enclosing circle would be the frame's own, pasted into a config as the lens
        raise no_edge
    cx, cy, radius = _fit_circle(inner)
    residual_px = float(np.sqrt(np.mean((np.hypot(inner[:, 0] - cx, inner[:, 1] - cy) - (radius - 0.5)) ** 2)))
    corners = {(x > cx, y > cy) for x, y in inner}
    clipped_all_round = radius >= max(cx, w - 1 - cx, cy, h - 1 - cy) and radius < math.hypot(max(cx, w - 1 - cx), max(cy, h - 1 - cy))
    if not (0 <= cx < w and 0 <= cy < h and clipped_all_round and residual_px <= CORNER_FIT_RESIDUAL_PX and len(corners) >= 3):
        raise no_edge  # the dark corners of a photo (vignetting, a dark floor), not the arcs of one circle
    return cx, cy, radius


def _fit_circle(points: np.ndarray) -> tuple[float, float, float]:
    """Kasa's least-squares circle through ``points`` ((K, 2) x, y of the last bright pixels)."""
    A = np.column_stack([points[:, 0], points[:, 1], np.ones(len(points))])
    rhs = (points**2).sum(axis=1)
    (a, b, c), *_ = np.linalg.lstsq(A, rhs, rcond=None)
    cx, cy = a / 2, b / 2
    radius = math.sqrt(max(c + cx**2 + cy**2, 0.0))
    # The fitted edge is the last bright pixel; the circle's edge lies half a pixel beyond.
    return float(cx), float(cy), float(radius + 0.5)


def benchmark(
    cfg: FisheyeConfig, frame_shape: tuple[int, int] = (960, 1920), size: int = 128, frames: int = 200,
    layout: Literal["mono", "stereo-sbs"] = "mono", seed: int = 0, view: View = View(),
) -> dict[str, float]:
    """Time ``to_tensor_input`` (of ``view``) on random frames: median and 95th-percentile ms per frame."""
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 256, size=(*frame_shape, 3), dtype=np.uint8)
    start = time.perf_counter()
    pre = Preprocessor(cfg, frame_shape, size=size, layout=layout, view=view)
    setup_ms = (time.perf_counter() - start) * 1e3
    for _ in range(5):  # warm caches and OpenCV's thread pool
        pre.to_tensor_input(frame)
    times = []
    for _ in range(frames):
        t0 = time.perf_counter()
        pre.to_tensor_input(frame)
        times.append((time.perf_counter() - t0) * 1e3)
    return {"setup_ms": setup_ms, "median_ms": float(np.median(times)), "p95_ms": float(np.percentile(times, 95))}
