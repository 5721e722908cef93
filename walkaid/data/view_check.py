"""Are a camera's frames a view of the configured fisheye? The verdict ``walkaid run``, ``walkaid replay``
and ``walkaid adapt`` give on a camera's first frames, and run and replay on later ones
(:class:`walkaid.runtime.loop.FramePreprocess`, adapt's reading of a walk).

Three looks at each of :data:`~walkaid.data.fisheye.SURROUND_FRAMES` frames (the first of a size; after them, the
last five of one frame in :data:`LOOK_EVERY_FRAMES`), each cheap:

- **the surround**: outside the configured circle a fisheye sees nothing. Lit there, the frames are
  another camera's (a rectilinear one, a dual fisheye read as one lens) or the circle is set in the
  wrong place (:func:`~walkaid.data.fisheye.surround_lit_share`);
- **the circle**: the fisheye circle the frames show (:func:`~walkaid.data.fisheye.find_fisheye_circle`
  on a copy about :data:`MEASURE_PX` across). One far from the configured circle that is a lens's
  edge (most of the image across, dark just outside nearly all round, lit well inside: not a lamp or
  a skylight in a dark scene) means a config set for another camera or resolution: a radius set too
  large leaves no surround in the frame to be lit, and the model reads a magnified middle of the lens;
- **the frame**: most of the view the model reads outside the frame is read as black
  (:attr:`~walkaid.data.fisheye.Preprocessor.off_frame_share`): a warning, whether the frames' own
  circle is the configured one (a sensor that cuts its lens's circle) or could not be measured.

A verdict is a fault (the wearer hears that the aid is not to be relied on, until a later
verdict finds the view right) only on strong evidence: a lit surround, or a lens edge far from the configured
circle. Everything else is a warning for the caregiver. Real fisheye frames with their measured circle
draw neither. A later verdict ends a fault only on strong evidence too: the frames' own lens edge measured on
the configured circle (a dark scene, where none is measured, keeps the last verdict).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from walkaid.config import FisheyeConfig
from walkaid.data.fisheye import (find_fisheye_circle, lens_circle, lens_rect, model_lenses, off_frame_words,
                                  surround_lit_share, surround_words)
from walkaid.errors import UserError

MEASURE_PX = 256  # the circle is measured on a copy of the lens image about this many pixels across
RADIUS_TOLERANCE = 1.4  # a configured radius over this many times the measured one (or under its inverse): set wrong
CENTRE_TOLERANCE = 0.2  # a configured centre further than this (times the measured radius) from the measured one
LENS_MIN_RADIUS = 0.35  # a lens's circle spans most of the lens image: its radius at least this times the shorter side
EDGE_OUTSIDE_SHARE = 0.8  # a lens's edge: dark just outside it at this share of the angles that see both sides
EDGE_INSIDE_SHARE = 0.5  # and lit well inside it (past a vignetted rim) at this share
CONFIGURED_LIT_SHARE = 0.1  # the configured circle is a lens's edge where lit well inside at this share (and dark outside)
LOOK_EVERY_FRAMES = 30  # after the first verdict, one frame in this many (10 s at 3 Hz) is looked at and judged again
STEADY_RADIUS = 1.1  # a lens's edge measured on the first frames varies less than this (largest over smallest radius)
EDGE_STEP = 0.04  # just outside: the radius times (1 + this); well inside: times (1 - 4 x this)
EDGE_MIN_ANGLES = 16  # of the 90 angles looked along, at least this many must see both sides within the frame


Circle = tuple[float, float, float]  # centre x, centre y, radius; pixels of the lens image


@dataclass(frozen=True)
class Look:
    """What one frame shows of its camera."""

    lit_share: float | None  # outside the configured circle (surround_lit_share)
    circles: tuple[Circle | None, ...]  # per lens the model reads: the circle measured, None where none is found
    edges: tuple[bool, ...]  # per lens: the measured circle is a lens's edge (see _measured)
    configured_edges: tuple[bool, ...] = ()  # per lens: the configured circle is one too, where the frame shows its rim


@dataclass(frozen=True)
class Verdict:
    words: str | None = None  # what is wrong; None: a view of the configured fisheye
    fault: bool = False  # True: the aid is not to be relied on; False: a warning for the caregiver
    kind: str | None = None  # what is wrong in a word the looks' varying measures leave the same: "lit", "circle", "cut", "off-frame"
    conclusive: bool = True  # False: the frames' own lens edge was not measured on the configured circle: no sign either way


def look(frame_bgr: np.ndarray, cfg: FisheyeConfig, layout: str = "mono") -> Look:
    """One frame's look: about 10 ms a lens (the circle's measure), for the frames judged only."""
    circles, edges, configured_edges = [], [], []
    for lens in model_lenses(cfg.lens, layout):
        lx, ly, lw, lh = lens_rect(lens, frame_bgr.shape[:2])
        circle, edge, configured_edge = _measured(frame_bgr[ly : ly + lh, lx : lx + lw], lens_circle(cfg, lw, lh))
        circles.append(circle)
        edges.append(edge)
        configured_edges.append(configured_edge)
    return Look(surround_lit_share(frame_bgr, cfg, layout), tuple(circles), tuple(edges), tuple(configured_edges))


def _measured(image: np.ndarray, configured: Circle) -> tuple[Circle | None, bool, bool]:
    """The circle the lens image shows (lens pixels); whether it is a lens's edge: one that spans most of the image,
    dark just outside nearly all round and lit well inside (a lamp, a window or a round skylight in a dark scene is
    not); and whether the ``configured`` circle is a lens's edge too where the frame shows it (dark just outside,
    lit well inside at some angles): then a smaller circle measured is the scene's darkness (a night path between
    dark walls under a black sky) and not the lens's."""
    h, w = image.shape[:2]
    scale = min(1.0, MEASURE_PX / max(h, w))
    small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else image
    small = small[..., :3] if small.ndim == 3 else small
    try:
        cx, cy, radius = find_fisheye_circle(small)
    except (UserError, ValueError, cv2.error):
        return None, False, False
    gray = small.max(axis=2) if small.ndim == 3 else small
    threshold = min(float(np.percentile(gray, 2)) + 12, 60)  # find_fisheye_circle's own
    angles = np.linspace(0, 2 * np.pi, 90, endpoint=False)

    def rim(x0: float, y0: float, r: float) -> tuple[int, float, float]:
        """Angles seeing both sides of the circle (x0, y0, r) within the image; of them, the share dark just
        outside and the share lit well inside (past a vignetted rim)."""
        step = max(2.0, EDGE_STEP * r)
        values, seen = [], np.ones(len(angles), bool)
        for at in (r + step, r - 4 * step):
            x, y = np.rint(x0 + at * np.cos(angles)).astype(int), np.rint(y0 + at * np.sin(angles)).astype(int)
            ok = (x >= 0) & (x < gray.shape[1]) & (y >= 0) & (y < gray.shape[0])
            v = np.zeros(len(angles))
            v[ok] = gray[y[ok], x[ok]]
            values.append(v)
            seen &= ok
        if not seen.any():
            return 0, 0.0, 0.0
        return int(seen.sum()), float((values[0] <= threshold)[seen].mean()), float((values[1] > threshold)[seen].mean())

    n, dark_outside, lit_inside = rim(cx, cy, radius)
    edge = (radius >= LENS_MIN_RADIUS * min(gray.shape[:2]) and n >= EDGE_MIN_ANGLES
            and dark_outside >= EDGE_OUTSIDE_SHARE and lit_inside >= EDGE_INSIDE_SHARE)
    ccx, ccy, cr = configured
    n, dark_outside, lit_inside = rim((ccx + 0.5) * scale - 0.5, (ccy + 0.5) * scale - 0.5, cr * scale)
    configured_edge = n >= EDGE_MIN_ANGLES and dark_outside >= EDGE_OUTSIDE_SHARE and lit_inside >= CONFIGURED_LIT_SHARE
    # pixel centres: x_small = (x + 0.5) * scale - 0.5
    return ((cx + 0.5) / scale - 0.5, (cy + 0.5) / scale - 0.5, radius / scale), edge, configured_edge


def verdict(looks: Sequence[Look], off_frame_share: float, cfg: FisheyeConfig, layout: str,
            frame_shape: tuple[int, int]) -> Verdict:
    """The verdict on a camera's frames (their :func:`look`; none where every one showed nothing), or none
    (``Verdict()``). A fault only on strong evidence (the wearer would hear it all walk): a lit surround, or a lens
    edge of the frames' own far from the configured circle; a view largely off the frame is a warning. A verdict
    that finds nothing wrong without the frames' own lens edge measured on the configured circle (a dark scene, an
    edge still changing, the lit part of a night scene smaller than the lens) is not :attr:`~Verdict.conclusive`:
    after a first verdict it says nothing new."""
    lit = surround_words([one.lit_share for one in looks], cfg, layout)
    if lit:
        return Verdict(lit, True, "lit")
    agreed = []  # per lens: the frames' own lens edge is the configured circle
    for i, lens in enumerate(model_lenses(cfg.lens, layout)):
        _, _, lw, lh = lens_rect(lens, frame_shape)
        configured = lens_circle(cfg, lw, lh)
        edges = [one.circles[i] for one in looks if one.edges[i]]
        configured_edge = any(one.configured_edges[i] for one in looks if one.configured_edges)
        if not looks or len(edges) * 2 < len(looks):
            agreed.append(False)  # no lens edge measured: nothing to say either way
            continue
        measured = tuple(float(np.median([c[k] for c in edges])) for k in range(3))
        if _agree(measured, configured):
            agreed.append(True)
            continue
        agreed.append(False)
        steady = max(c[2] for c in edges) <= STEADY_RADIUS * min(c[2] for c in edges)  # not an exposure still settling
        if steady and not configured_edge:
            return Verdict(_circle_words(measured, configured, lens), True, "circle")
    off = off_frame_words(off_frame_share, cfg)
    if off and all(agreed):
        return Verdict(f"{off}: the frames' own circle is the configured one, so this camera's sensor cuts its circle, "
                       "and the aid's warnings mean less with it", False, "cut")
    if off:
        return Verdict(f"{off}: check the circle (walkaid dataset find-circle IMAGE measures it on a saved frame): one set "
                       "for another camera or resolution, or a lens whose circle the frame cuts", False, "off-frame", False)
    return Verdict(conclusive=all(agreed))


def _agree(measured: Circle, configured: Circle) -> bool:
    (mx, my, mr), (cx, cy, cr) = measured, configured
    return (1 / RADIUS_TOLERANCE <= cr / mr <= RADIUS_TOLERANCE) and math.hypot(cx - mx, cy - my) <= CENTRE_TOLERANCE * mr


def _circle_words(measured: Circle, configured: Circle, lens: str) -> str:
    (mx, my, mr), (cx, cy, cr) = measured, configured
    where = "" if lens == "single" else f" (the {lens.removeprefix('dual-')} lens)"
    return (f"the fisheye circle in these frames{where} measures centre ({mx:.1f}, {my:.1f}) px, radius {mr:.1f} px, "
            f"where the config places it at ({cx:.1f}, {cy:.1f}), radius {cr:.1f} px: set fisheye.center_x_px, "
            f"center_y_px and radius_px to what it measures (walkaid dataset find-circle IMAGE measures them on a saved frame)")
