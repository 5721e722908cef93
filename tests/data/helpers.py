"""Tiny synthetic walks for the data tests (no simulator, no shared data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from walkaid.data.walk import CameraModel, TruthRow, WalkMeta
from walkaid.data.walk_writer import WalkWriter


def fisheye_frame(height_px: int, width_px: int, value: int, rng: np.random.Generator, circle: bool = True) -> np.ndarray:
    """A BGR frame: a bright textured disc (the fisheye image) on black; ``value`` tints it."""
    frame = np.zeros((height_px, width_px, 3), np.uint8)
    yy, xx = np.mgrid[:height_px, :width_px]
    r = min(height_px, width_px) / 2 - 1
    inside = (yy - (height_px - 1) / 2) ** 2 + (xx - (width_px - 1) / 2) ** 2 <= r**2 if circle else np.ones_like(yy, bool)
    noise = rng.integers(0, 30, size=(height_px, width_px, 3))
    frame[inside] = np.clip(value + noise[inside], 0, 255).astype(np.uint8)
    return frame


def write_walk(
    path: Path,
    speeds_mps: list[float],
    *,
    building: str = "b0",
    fps: float = 3.0,
    size_px: int = 32,
    layout: str = "mono",
    video: str = "png",
    truth: list[bool] | None = None,
    depth: bool = False,
    seed: int = 0,
) -> Path:
    """Write a walk whose frame i has speed ``speeds_mps[i]`` and brightness encoding i."""
    rng = np.random.default_rng(seed)
    width = size_px * (2 if layout == "stereo-sbs" else 1)
    meta = WalkMeta(fps=fps, width_px=width, height_px=size_px, layout=layout, camera=CameraModel(),
                    source="test", building=building)
    with WalkWriter(path, meta, video=video) as writer:
        for i, speed in enumerate(speeds_mps):
            if layout == "stereo-sbs":
                image = np.concatenate([fisheye_frame(size_px, size_px, 60, rng), fisheye_frame(size_px, size_px, 180, rng)], axis=1)
            else:
                image = fisheye_frame(size_px, size_px, (i * 7) % 200, rng)
            row = TruthRow(traversable=truth[i], hazard_id=None if truth[i] else f"h{i}",
                           hazard_type=None if truth[i] else "box", hazard_distance_m=None if truth[i] else 1.5,
                           hazard_bearing_deg=None if truth[i] else -10.0) if truth is not None else None
            writer.add(image, t_s=i / fps, speed_mps=speed, yaw_rate_rps=0.0, truth=row,
                       depth=np.full((size_px, width), 1.0 + i, np.float32) if depth else None)
    return path
