"""The floor plan of a building being generated (:class:`Plan`), and finishing it into a Building.

The floor plan is carved into an occupancy grid (``cell_m``): corridors (a main corridor with
perpendicular branches) and rooms beside them, joined by doorways. Hazards are added to it as
render primitives. Finishing rasterises it: the free, walkable and region grids, the walls as the
boundary of the free cells merged into straight segments, windows and light, and the poses from
which each hazard can be approached.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from walkaid.data.sim.building import (
    WALKER_CLEARANCE_M, Box, Building, Corridor, Cylinder, Hazard, Lighting, Pane, Pit, Region, clearance_m,
)
from walkaid.data.sim.textures import Material, random_material

FLOOR_PATTERNS = ("plain", "tiles", "planks", "carpet", "concrete", "marble")
WALL_PATTERNS = ("plain", "panels", "brick", "concrete", "tiles", "plain")


class Plan:
    """Mutable state while a building is generated; :meth:`finish` turns it into a Building."""

    def __init__(self, seed: int, rng: np.random.Generator, style: str, ceiling_m: float, cell_m: float):
        self.seed, self.rng, self.style, self.ceiling_m, self.cell_m = seed, rng, style, ceiling_m, cell_m
        # Hazards and light draw from their own streams: adding a hazard changes nothing else.
        self.hazard_rng = np.random.default_rng([seed, 1])
        self.light_rng = np.random.default_rng([seed, 2])
        self.materials: list[Material] = []
        self.regions: list[Region] = []
        self.rects: list[tuple[tuple[float, float, float, float], int]] = []  # (rect, region)
        self.doorways: list[tuple[tuple[float, float, float, float], int]] = []
        self.corridors: list[Corridor] = []
        self.arms: list[tuple[Corridor, float]] = []  # (corridor seen from its root, first free metre)
        self.boxes: list[Box] = []
        self.cylinders: list[Cylinder] = []
        self.panes: list[Pane] = []
        self.pits: list[Pit] = []
        self.hazards: list[Hazard] = []
        self.counts: dict[str, int] = {}
        floor_pool = [self.material(random_material(rng, FLOOR_PATTERNS)) for _ in range(2)]
        wall_pool = [self.material(random_material(rng, WALL_PATTERNS)) for _ in range(2)]
        self.ceiling = self.material(random_material(rng, ("plain", "tiles", "panels")))
        self.floor_pool, self.wall_pool = floor_pool, wall_pool
        self.window = self.material(Material("plain", (245.0, 240.0, 235.0), 2.0, int(rng.integers(2**31))))

    # -- materials and regions
    def material(self, m: Material) -> int:
        self.materials.append(m)
        return len(self.materials) - 1

    def pool_material(self) -> int:
        """A hazard material: the building's own floor or wall materials, or a fresh one from the pool."""
        if self.hazard_rng.random() < 0.35:
            return int(self.hazard_rng.choice(self.floor_pool + self.wall_pool))
        return self.material(random_material(self.hazard_rng))

    def region(self, kind: str) -> int:
        rng = self.rng
        pick = 0 if kind == "corridor" else int(rng.integers(2))
        self.regions.append(Region(kind, self.floor_pool[pick], self.wall_pool[pick], self.ceiling,
                                   float(rng.uniform(0.8, 1.15))))
        return len(self.regions) - 1

    # -- layout
    def corridor(self, rect, axis: int, root_end: int) -> Corridor:
        region = self.region("corridor")
        self.rects.append((rect, region))
        c = Corridor(rect, axis, root_end, region)
        self.corridors.append(c)
        return c

    def room_beside(self, c: Corridor, side: int, wall_m: float) -> None:
        """Try to put a room on one side of corridor ``c`` with a doorway into it."""
        rng = self.rng
        x0, y0, x1, y1 = c.rect
        depth, width = rng.uniform(3.0, 6.0), rng.uniform(3.0, 7.0)
        length = c.length_m
        if length < width + 1.0:
            return
        start = rng.uniform(0.5, length - width - 0.5)
        if c.axis == 0:
            rx0, rx1 = x0 + start, x0 + start + width
            ry0, ry1 = (y1 + wall_m, y1 + wall_m + depth) if side > 0 else (y0 - wall_m - depth, y0 - wall_m)
        else:
            ry0, ry1 = y0 + start, y0 + start + width
            rx0, rx1 = (x1 + wall_m, x1 + wall_m + depth) if side > 0 else (x0 - wall_m - depth, x0 - wall_m)
        rect = (rx0, ry0, rx1, ry1)
        grow = wall_m - 0.05
        if any(overlaps((rx0 - grow, ry0 - grow, rx1 + grow, ry1 + grow), r) for r, _ in self.rects):
            return
        region = self.region("room")
        self.rects.append((rect, region))
        door_w = rng.uniform(1.0, 1.5)
        d0 = start + rng.uniform(0.3, width - door_w - 0.3)
        if c.axis == 0:
            door = (x0 + d0, min(y1, ry0) if side > 0 else ry1, x0 + d0 + door_w, ry0 if side > 0 else y0)
        else:
            door = (min(x1, rx0) if side > 0 else rx1, y0 + d0, rx0 if side > 0 else x0, y0 + d0 + door_w)
        if side > 0:
            door = (door[0], y1 - 0.05, door[2], ry0 + 0.05) if c.axis == 0 else (x1 - 0.05, door[1], rx0 + 0.05, door[3])
        else:
            door = (door[0], ry1 - 0.05, door[2], y0 + 0.05) if c.axis == 0 else (rx1 - 0.05, door[1], x0 + 0.05, door[3])
        self.doorways.append((door, region))

    # -- hazards
    def new_hazard(self, kind: str) -> int:
        n = self.counts.get(kind, 0) + 1
        self.counts[kind] = n
        self.hazards.append(Hazard(f"{kind}-{n}", kind, np.zeros((0, 2))))
        return len(self.hazards) - 1

    def add_box(self, h: int, centre, half, yaw, z0, z1, material) -> Box:
        box = Box((float(centre[0]), float(centre[1])), (float(half[0]), float(half[1])), float(yaw), float(z0),
                  float(z1), int(material), h)
        self.boxes.append(box)
        return box

    def add_cylinder(self, h: int, centre, radius, z0, z1, material) -> Cylinder:
        cyl = Cylinder((float(centre[0]), float(centre[1])), float(radius), float(z0), float(z1), int(material), h)
        self.cylinders.append(cyl)
        return cyl

    def set_points(self, h: int, points: list[np.ndarray]) -> None:
        self.hazards[h].points = np.concatenate(points)

    def finish(self, name: str, start: tuple[float, float, float]) -> Building:
        return _finish(self, name, start)


def overlaps(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


# --------------------------------------------------------------------------- assembling


def _grid_walls(free: np.ndarray, region_map: np.ndarray, origin: tuple[float, float], cell_m: float):
    """Boundary of the free cells as merged segments: p0, p1, normal (into free), region (M,).

    In the padded grid, line k of the row boundaries separates rows k-1 and k of ``free``
    (y = origin + k * cell); a run of padded columns [start, stop) spans x from
    origin + (start - 1) * cell to origin + (stop - 1) * cell. Columns likewise.
    """
    p0, p1, normal, region = [], [], [], []
    padded = np.pad(free, 1)
    regions = np.pad(region_map, 1, constant_values=-1).astype(np.int64)
    for axis in (0, 1):
        low, high = (padded[:-1, :], padded[1:, :]) if axis == 0 else (padded[:, :-1], padded[:, 1:])
        r_low, r_high = (regions[:-1, :], regions[1:, :]) if axis == 0 else (regions[:, :-1], regions[:, 1:])
        side = np.where(high, 1, -1)  # +1: the free cell is on the high side
        reg = np.where(high, r_high, r_low)
        # One key per boundary cell: which side is free and whose region; 0 where no boundary.
        key = np.where(low != high, side * 100000 + reg + 1, 0)
        lines = key if axis == 0 else key.T
        for k in np.flatnonzero(lines.any(axis=1)):
            row = lines[k]
            change = np.flatnonzero(np.diff(np.concatenate([[0], row, [0]])) != 0)
            for start, stop in zip(change[:-1], change[1:]):
                value = int(row[start])
                if value == 0:
                    continue
                s = 1 if value > 0 else -1
                fixed = k * cell_m
                lo, hi = (start - 1) * cell_m, (stop - 1) * cell_m
                if axis == 0:
                    p0.append((origin[0] + lo, origin[1] + fixed))
                    p1.append((origin[0] + hi, origin[1] + fixed))
                    normal.append((0.0, float(s)))
                else:
                    p0.append((origin[0] + fixed, origin[1] + lo))
                    p1.append((origin[0] + fixed, origin[1] + hi))
                    normal.append((float(s), 0.0))
                region.append(value - s * 100000 - 1)
    return np.array(p0, float), np.array(p1, float), np.array(normal, float), np.array(region, int)


def _rasterise(plan: Plan, origin: tuple[float, float], shape: tuple[int, int]):
    """free, region_map and walkable grids from the plan's rectangles and hazards."""
    c = plan.cell_m
    free = np.zeros(shape, bool)
    region_map = np.full(shape, -1, np.int16)

    def cells(rect):
        x0, y0, x1, y1 = rect
        j0, j1 = int(round((x0 - origin[0]) / c)), int(round((x1 - origin[0]) / c))
        i0, i1 = int(round((y0 - origin[1]) / c)), int(round((y1 - origin[1]) / c))
        return slice(max(i0, 0), max(i1, 0)), slice(max(j0, 0), max(j1, 0))

    for rect, region in plan.rects + plan.doorways:
        rows, cols = cells(rect)
        free[rows, cols] = True
        region_map[rows, cols] = np.where(region_map[rows, cols] < 0, region, region_map[rows, cols])
    blocked = np.zeros(shape, np.uint8)

    def to_px(xy):
        return np.round((np.asarray(xy) - np.array(origin)) / c).astype(np.int32)

    for box in plan.boxes:
        if box.z_bottom_m < 1.9:
            cv2.fillConvexPoly(blocked, to_px(box.corners()), 1)
    for cyl in plan.cylinders:
        if cyl.z_bottom_m < 1.9:
            cv2.circle(blocked, tuple(int(v) for v in to_px(cyl.centre)), max(1, int(round(cyl.radius_m / c))), 1, -1)
    for pane in plan.panes:
        cv2.line(blocked, tuple(int(v) for v in to_px(pane.p0)), tuple(int(v) for v in to_px(pane.p1)), 1, 2)
    for pit in plan.pits:
        rows, cols = cells(pit.rect)
        blocked[rows, cols] = 1
    return free, region_map, free & (blocked == 0)


def _approaches(building: Building, hazard: Hazard, corridor_pose: tuple[np.ndarray, float] | None) -> np.ndarray:
    """Poses about two metres from a hazard, facing it, with a clear straight walk to it."""
    clearance = clearance_m(building)
    poses = []
    if corridor_pose is not None:
        at, yaw = corridor_pose
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        for back in (2.2, 1.8, 2.8):
            for side in (0.0, 0.25, -0.25):
                p = at - fwd * back + np.array([-fwd[1], fwd[0]]) * side
                poses.append((p[0], p[1], yaw))
    else:
        centre = hazard.points.mean(axis=0)
        radius = float(np.max(np.linalg.norm(hazard.points - centre, axis=1)))
        for a in np.linspace(0, 2 * math.pi, 16, endpoint=False):
            p = centre + (radius + 2.0) * np.array([math.cos(a), math.sin(a)])
            poses.append((p[0], p[1], a + math.pi))
    keep = []
    for x, y, yaw in poses:
        row, col = building.cell_of(np.array([x, y]))
        if clearance[row, col] < WALKER_CLEARANCE_M:
            continue
        # The straight line towards the hazard must stay walkable until close to it.
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        d = np.linalg.norm(hazard.points - np.array([x, y]), axis=1).min()
        line = np.array([x, y]) + np.linspace(0, max(d - 0.3, 0.0), 20)[:, None] * fwd
        r, cc = building.cell_of(line)
        if building.walkable[r, cc].all():
            keep.append((x, y, math.atan2(math.sin(yaw), math.cos(yaw))))
    return np.array(keep, float).reshape(-1, 3)


def _finish(plan: Plan, name: str, start: tuple[float, float, float]) -> Building:
    rng = plan.light_rng
    all_rects = [r for r, _ in plan.rects + plan.doorways]
    margin = 1.0
    x_min = min(r[0] for r in all_rects) - margin
    y_min = min(r[1] for r in all_rects) - margin
    x_max = max(r[2] for r in all_rects) + margin
    y_max = max(r[3] for r in all_rects) + margin
    origin = (x_min, y_min)
    shape = (int(math.ceil((y_max - y_min) / plan.cell_m)), int(math.ceil((x_max - x_min) / plan.cell_m)))
    free, region_map, walkable = _rasterise(plan, origin, shape)
    p0, p1, normal, wall_region = _grid_walls(free, region_map, origin, plan.cell_m)
    wall_material = np.array([plan.regions[r].wall for r in wall_region], int)
    # Windows: long corridor walls with no room behind them.
    has_windows = rng.random() < 0.6
    length = np.linalg.norm(p1 - p0, axis=1)
    behind = (p0 + p1) / 2 - normal * 0.35
    row = np.clip(((behind[:, 1] - origin[1]) / plan.cell_m).astype(int), 0, shape[0] - 1)
    col = np.clip(((behind[:, 0] - origin[0]) / plan.cell_m).astype(int), 0, shape[1] - 1)
    corridor_wall = np.array([plan.regions[r].kind == "corridor" for r in wall_region])
    window = has_windows & corridor_wall & (length > 2.5) & ~free[row, col] & (rng.random(len(p0)) < 0.7)
    tall = plan.style == "hall"
    band = (0.1, plan.ceiling_m - 0.3) if tall else (float(rng.uniform(0.8, 1.0)), float(rng.uniform(2.0, 2.4)))
    every = float(rng.uniform(1.5, 3.0))
    sun = bool(has_windows and rng.random() < 0.7)
    sun_angle = rng.uniform(0, 2 * math.pi)
    key_angle = rng.uniform(0, 2 * math.pi)
    warm = rng.uniform(-0.08, 0.08)
    lighting = Lighting(
        ambient=float(rng.uniform(0.55, 1.1)),
        balance_bgr=(1.0 - warm, 1.0, 1.0 + warm),
        key_dir=(math.cos(key_angle), math.sin(key_angle)),
        shadow_strength=float(rng.uniform(0.45, 0.7) if sun else rng.uniform(0.15, 0.4)),
        shadow_length=float(rng.uniform(0.6, 1.6) if sun else rng.uniform(0.1, 0.4)),
        sun=sun,
        sun_dir=(math.cos(sun_angle), math.sin(sun_angle)),
        sun_tan_elevation=float(math.tan(math.radians(rng.uniform(20, 50)))),
        sun_gain=float(rng.uniform(1.6, 2.4)),
        ceiling_light_every_m=float(rng.uniform(2.4, 4.0)),
    )
    building = Building(
        name=name, style=plan.style, cell_m=plan.cell_m, origin=origin, free=free, walkable=walkable,
        region_map=region_map, regions=plan.regions, corridors=plan.corridors, ceiling_m=plan.ceiling_m,
        materials=plan.materials, wall_p0=p0, wall_p1=p1, wall_normal=normal, wall_material=wall_material,
        wall_window=window, window_band_m=band, window_every_m=every,
        window_width_m=float(every * rng.uniform(0.5, 0.85)), window_material=plan.window,
        boxes=plan.boxes, cylinders=plan.cylinders, panes=plan.panes, pits=plan.pits, hazards=plan.hazards,
        lighting=lighting, start=start,
    )
    for hazard, pose in zip(building.hazards, plan.hazard_poses):
        hazard.approaches = _approaches(building, hazard, pose)
    return building
