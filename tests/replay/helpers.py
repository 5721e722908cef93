"""Scripted walks for the replay tests: truth rows with obstacles exactly where a test wants them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from walkaid.data.walk import TRUTH_DTYPE, CameraModel, TruthRow, WalkMeta
from walkaid.data.walk_writer import WalkWriter

FPS = 3.0


def in_circle(image: np.ndarray) -> np.ndarray:
    """``image`` as a fisheye shows it: black outside the circle touching its shorter sides (a lit surround is
    a fault of its own: frames of another camera)."""
    h, w = image.shape[:2]
    yy, xx = np.mgrid[:h, :w]
    inside = np.hypot(yy - (h - 1) / 2, xx - (w - 1) / 2) <= min(h, w) / 2
    return image * inside[..., None].astype(image.dtype)


def scripted_truth(n: int, hazards: list[tuple[str, int, int]], kind: str = "box") -> list[TruthRow]:
    """Truth rows for ``n`` frames at FPS: each (id, first, last) obstacle is in the walking corridor from
    ``first`` to ``last``, approached at 1 m/s so that it is 1.0 m ahead at ``last - 1`` (not traversable
    within the 4.5 m horizon); the corridor is free elsewhere."""
    from walkaid.horizon import HORIZON_M

    rows = [TruthRow(traversable=True) for _ in range(n)]
    for hazard_id, first, last in hazards:
        for i in range(first, last + 1):
            distance_m = round(1.0 + (last - 1 - i) / FPS, 6)
            rows[i] = TruthRow(traversable=distance_m > HORIZON_M, hazard_id=hazard_id, hazard_type=kind,
                               hazard_distance_m=distance_m, hazard_bearing_deg=0.0, corridor_distance_m=distance_m)
    return rows


def write_scripted_walk(path: Path, truth: list[TruthRow], size_px: int = 32, video: str = "png") -> Path:
    rng = np.random.default_rng(0)
    meta = WalkMeta(fps=FPS, width_px=size_px, height_px=size_px, camera=CameraModel(), source="test", building="t")
    with WalkWriter(path, meta, video=video) as writer:
        for i, row in enumerate(truth):
            image = rng.integers(0, 255, (size_px, size_px, 3), dtype=np.uint8)
            writer.add(image, t_s=i / FPS, speed_mps=1.0, yaw_rate_rps=0.0, truth=row)
    return path


def truth_array(rows) -> np.ndarray:
    out = np.zeros(len(rows), TRUTH_DTYPE)
    for i, r in enumerate(rows):
        nan = np.nan
        out[i] = (i, i / FPS, int(r.traversable), r.hazard_id or "", r.hazard_type or "",
                  nan if r.hazard_distance_m is None else r.hazard_distance_m, nan,
                  nan if r.corridor_distance_m is None else r.corridor_distance_m)
    return out
