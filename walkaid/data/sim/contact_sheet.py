"""A contact sheet: one frame in front of every hazard type, plus free views of several building styles.

It is for looking at: does each hazard read as what it is, and do safe views look alike?
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from walkaid.data.sim.building import Building
from walkaid.data.sim.camera import FisheyeLens
from walkaid.data.sim.generate import STYLES, generate_building
from walkaid.data.sim.hazards import HAZARD_TYPES
from walkaid.data.sim.render import CameraPose, Renderer
from walkaid.data.sim.truth import GroundTruth

MAX_BYTES = 1_000_000


def _pose_in_front(building: Building, hazard_index: int, distance_m: float) -> tuple[float, float, float] | None:
    """A pose on one of the hazard's approach lines, ``distance_m`` from its nearest point."""
    hazard = building.hazards[hazard_index]
    for x, y, yaw in hazard.approaches:
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        rel = hazard.points - [x, y]
        along = rel @ fwd
        lateral = np.abs(rel @ np.array([-fwd[1], fwd[0]]))
        lane = (along > 0) & (lateral < 0.4)
        if lane.any():
            gap = float(along[lane].min())
            p = np.array([x, y]) + fwd * (gap - distance_m)
            return float(p[0]), float(p[1]), float(yaw)
    return None


def hazard_views(size_px: int = 256, seed: int = 0, distance_m: float = 0.8):
    """(hazard type, building, pose) for every hazard type, in HAZARD_TYPES order."""
    for k, kind in enumerate(HAZARD_TYPES):
        for attempt in range(40):
            building = generate_building(seed * 1000 + k * 50 + attempt, hazard_types=[kind])
            found = [i for i, h in enumerate(building.hazards) if h.type == kind and len(h.approaches)]
            if found:
                pose = _pose_in_front(building, found[0], distance_m)
                if pose is not None:
                    yield kind, building, pose
                    break


def write_contact_sheet(path: str | Path, size_px: int = 256, seed: int = 0, tile_px: int = 192) -> Path:
    """Render and write the sheet as PNG (under 1 MB: tiles shrink until it fits)."""
    tiles = []
    for kind, building, (x, y, yaw) in hazard_views(size_px, seed):
        renderer = Renderer(building, FisheyeLens(size_px), 0.0, seed=seed)
        image, _ = renderer.render(CameraPose(x, y, 1.0, yaw))
        row = GroundTruth(building).at(x, y, yaw)
        state = "blocked" if not row.traversable else "free"
        tiles.append((image, f"{kind} ({state} {row.hazard_distance_m or 0:.1f}m) {building.style}"))
    styles_seen = set()
    for s in range(seed * 1000 + 900, seed * 1000 + 1000):
        building = generate_building(s, hazard_types=[])
        if building.style in styles_seen:
            continue
        styles_seen.add(building.style)
        renderer = Renderer(building, FisheyeLens(size_px), 0.0, seed=s)
        x, y, yaw = building.start
        image, _ = renderer.render(CameraPose(x + 1.0, y, 1.0, yaw))
        row = GroundTruth(building).at(x + 1.0, y, yaw)
        tiles.append((image, f"free view: {building.style}{'' if row.traversable else ' (blocked?)'}"))
        if len(styles_seen) == len(STYLES):
            break
    path = Path(path)
    while True:
        sheet = _grid(tiles, tile_px)
        ok, data = cv2.imencode(".png", sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if len(data) < MAX_BYTES or tile_px <= 96:
            break
        tile_px -= 16
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data.tobytes())
    return path


def _grid(tiles, tile_px: int, columns: int = 4) -> np.ndarray:
    caption = 18
    rows = math.ceil(len(tiles) / columns)
    sheet = np.zeros((rows * (tile_px + caption), columns * tile_px, 3), np.uint8)
    for i, (image, text) in enumerate(tiles):
        r, c = divmod(i, columns)
        y0, x0 = r * (tile_px + caption), c * tile_px
        sheet[y0: y0 + tile_px, x0: x0 + tile_px] = cv2.resize(image, (tile_px, tile_px), interpolation=cv2.INTER_AREA)
        cv2.putText(sheet, text, (x0 + 3, y0 + tile_px + 13), cv2.FONT_HERSHEY_SIMPLEX, 0.36, (255, 255, 255), 1,
                    cv2.LINE_AA)
    return sheet
