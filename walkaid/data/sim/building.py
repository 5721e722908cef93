"""A building as plain geometry: floor plan, walls, hazards, materials, light.

The world is 2.5D: a flat floor at z = 0, a flat ceiling, vertical walls, and hazards that are
vertical extrusions (boxes, cylinders, glass panes) or holes in the floor (stairs going down,
platform edges). x and y are horizontal metres, z is up; a yaw of 0 faces +x.

The walls are the boundary of the free cells of an occupancy grid (``cell_m``), merged into
straight segments. Every hazard has a stable id (``"<type>-<n>"``) and type, its render
primitives, and boundary points for the ground truth. Every wall segment has an id too
(``"wall-<n>"``): a wall met head-on counts as a dead end. Buildings are generated in
generate.py (through floorplan.py and hazards.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from walkaid.data.sim.textures import Material

POINT_SPACING_M = 0.05


@dataclass
class Corridor:
    """An axis-aligned corridor: ``rect`` (x0, y0, x1, y1); ``axis`` 0 runs along x, 1 along y.

    ``root_end`` is 0 when its low end joins the rest of the building, 1 when its high end does.
    """

    rect: tuple[float, float, float, float]
    axis: int
    root_end: int
    region: int
    blocked: bool = False

    @property
    def width_m(self) -> float:
        x0, y0, x1, y1 = self.rect
        return (y1 - y0) if self.axis == 0 else (x1 - x0)

    @property
    def length_m(self) -> float:
        x0, y0, x1, y1 = self.rect
        return (x1 - x0) if self.axis == 0 else (y1 - y0)

    def point(self, along_m: float, across_m: float = 0.0) -> np.ndarray:
        """A point ``along_m`` from the root end, ``across_m`` to the left of the way out."""
        x0, y0, x1, y1 = self.rect
        sign = 1.0 if self.root_end == 0 else -1.0
        if self.axis == 0:
            start = x0 if self.root_end == 0 else x1
            return np.array([start + sign * along_m, (y0 + y1) / 2 + sign * across_m])
        start = y0 if self.root_end == 0 else y1
        return np.array([(x0 + x1) / 2 - sign * across_m, start + sign * along_m])

    @property
    def outward_yaw(self) -> float:
        """The yaw of walking from the root end to the far end."""
        base = 0.0 if self.axis == 0 else math.pi / 2
        return base if self.root_end == 0 else base + math.pi


@dataclass
class Region:
    """A corridor or room: the materials of its floor, walls and ceiling."""

    kind: str
    floor: int
    wall: int
    ceiling: int
    light_gain: float


@dataclass
class Box:
    """An extruded rectangle: centre (x, y), half sizes along its own axes, yaw, z range."""

    centre: tuple[float, float]
    half_m: tuple[float, float]
    yaw_rad: float
    z_bottom_m: float
    z_top_m: float
    material: int
    hazard: int

    def corners(self) -> np.ndarray:
        """(4, 2) footprint corners, counter-clockwise."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        hx, hy = self.half_m
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        return local @ np.array([[c, s], [-s, c]]) + np.array(self.centre)


@dataclass
class Cylinder:
    """An extruded circle (poles, people)."""

    centre: tuple[float, float]
    radius_m: float
    z_bottom_m: float
    z_top_m: float
    material: int
    hazard: int


@dataclass
class Pane:
    """A glass pane from p0 to p1, floor to ``z_top_m``; opaque frame bars, see-through glass."""

    p0: tuple[float, float]
    p1: tuple[float, float]
    z_top_m: float
    alpha: float
    frame_material: int
    mullion_every_m: float
    handle: bool
    hazard: int


@dataclass
class Pit:
    """A hole in the floor, axis-aligned ``rect``, descending along ``axis`` in ``direction`` (+1/-1).

    ``steps`` treads of ``run_m`` each ``rise_m`` lower than the last, then the bottom at
    ``depth_m`` until the far edge; a platform edge is one step (``steps`` = 1, long run).
    """

    rect: tuple[float, float, float, float]
    axis: int
    direction: int
    steps: int
    rise_m: float
    run_m: float
    depth_m: float
    material: int
    bottom_material: int
    hazard: int


@dataclass
class Hazard:
    """One ground-truth hazard: stable ``id``, ``type``, boundary ``points`` (P, 2) in metres.

    ``approaches``: (A, 3) poses (x, y, yaw) about two metres away, facing it, from which a
    walker can walk straight at it.
    """

    id: str
    type: str
    points: np.ndarray
    approaches: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


@dataclass
class Lighting:
    """Building-wide light: gains, colour balance, a key light for shading and shadows, the sun."""

    ambient: float
    balance_bgr: tuple[float, float, float]
    key_dir: tuple[float, float]
    shadow_strength: float
    shadow_length: float
    sun: bool
    sun_dir: tuple[float, float]
    sun_tan_elevation: float
    sun_gain: float
    ceiling_light_every_m: float


@dataclass
class Building:
    """Everything the renderer, walker and ground truth need to know about one building."""

    name: str
    style: str
    cell_m: float
    origin: tuple[float, float]
    free: np.ndarray  # bool (H, W): inside rooms, corridors and doorways
    walkable: np.ndarray  # bool (H, W): free and not covered by a hazard or a hole
    region_map: np.ndarray  # int16 (H, W): region index, -1 in walls
    regions: list[Region]
    corridors: list[Corridor]
    ceiling_m: float
    materials: list[Material]
    wall_p0: np.ndarray  # (M, 2)
    wall_p1: np.ndarray  # (M, 2)
    wall_normal: np.ndarray  # (M, 2), pointing into the free side
    wall_material: np.ndarray  # (M,) int
    wall_window: np.ndarray  # (M,) bool
    window_band_m: tuple[float, float]
    window_every_m: float
    window_width_m: float
    window_material: int
    boxes: list[Box]
    cylinders: list[Cylinder]
    panes: list[Pane]
    pits: list[Pit]
    hazards: list[Hazard]
    lighting: Lighting
    start: tuple[float, float, float]  # x, y, yaw

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grid (row, column) of points (..., 2), clipped to the grid."""
        col = np.clip(((xy[..., 0] - self.origin[0]) / self.cell_m).astype(np.int64), 0, self.free.shape[1] - 1)
        row = np.clip(((xy[..., 1] - self.origin[1]) / self.cell_m).astype(np.int64), 0, self.free.shape[0] - 1)
        return row, col

    def wall_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Points along every wall segment every POINT_SPACING_M: (P, 2) and their segment (P,)."""
        points, owner = [], []
        for i, (a, b) in enumerate(zip(self.wall_p0, self.wall_p1)):
            pts = sample_segment(a, b)
            points.append(pts)
            owner.append(np.full(len(pts), i))
        return np.concatenate(points), np.concatenate(owner)


# --------------------------------------------------------------------------- helpers


def sample_segment(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(2, int(math.ceil(np.linalg.norm(b - a) / POINT_SPACING_M)) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return a + t * (b - a)


def sample_polygon(corners: np.ndarray) -> np.ndarray:
    return np.concatenate([sample_segment(corners[i], corners[(i + 1) % len(corners)]) for i in range(len(corners))])


def sample_circle(centre: tuple[float, float], radius_m: float) -> np.ndarray:
    n = max(8, int(2 * math.pi * radius_m / POINT_SPACING_M))
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.stack([centre[0] + radius_m * np.cos(a), centre[1] + radius_m * np.sin(a)], axis=1)


WALKER_CLEARANCE_M = 0.45


def distance_to_blocked_m(walkable: np.ndarray, cell_m: float) -> np.ndarray:
    """Distance (H, W) in metres from each cell of a ``walkable`` grid to the nearest cell that is not."""
    return cv2.distanceTransform(walkable.astype(np.uint8), cv2.DIST_L2, 5) * cell_m


def clearance_m(building: Building) -> np.ndarray:
    """Distance (H, W) in metres from each cell to the nearest wall, hazard or hole (cached on the building)."""
    cached = getattr(building, "_clearance", None)
    if cached is None:
        cached = distance_to_blocked_m(building.walkable, building.cell_m)
        building._clearance = cached
    return cached
