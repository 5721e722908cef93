"""Generating buildings: a main corridor with branches, rooms beside them, hazards placed along them.

:func:`generate_building` draws a random building for a seed; :func:`straight_corridor` builds one
straight corridor with hazards placed exactly, for tests and benchmarks. Both fill a
:class:`~walkaid.data.sim.floorplan.Plan` and finish it into a
:class:`~walkaid.data.sim.building.Building`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from walkaid.data.sim.building import Building, Corridor, sample_segment
from walkaid.data.sim.floorplan import Plan, overlaps
from walkaid.data.sim.hazards import CORRIDOR_HAZARDS, HAZARD_TYPES, OBJECT_REACH_M, place_across, place_object


@dataclass(frozen=True)
class BuildingSettings:
    """How big and how varied generated buildings are."""

    cell_m: float = 0.1
    main_length_m: tuple[float, float] = (24.0, 40.0)
    branches: tuple[int, int] = (2, 4)
    branch_length_m: tuple[float, float] = (7.0, 14.0)
    wall_thickness_m: float = 0.2
    hazards: tuple[int, int] = (8, 12)
    # Free-standing hazards in corridors leave at least this much room on one side (None: anywhere).
    passage_m: float | None = None
    # Each hazard of a building of a different type (so every type turns up across a few buildings).
    distinct_hazards: bool = False


STYLES = {
    # style: corridor width range (m), ceiling height range (m)
    "office": ((1.8, 2.4), (2.6, 2.9)),
    "school": ((2.4, 3.2), (2.9, 3.3)),
    "hospital": ((2.2, 2.8), (2.7, 3.0)),
    "hall": ((4.5, 7.0), (3.5, 4.5)),
}


def _far_enough(plan: Plan, xy: np.ndarray, min_m: float) -> bool:
    return all(len(h.points) == 0 or np.linalg.norm(h.points - xy, axis=1).min() > min_m for h in plan.hazards)


def generate_building(seed: int, settings: BuildingSettings = BuildingSettings(),
                      hazard_types: list[str] | None = None) -> Building:
    """A random building for ``seed``: main corridor, branches, rooms, hazards, materials, light.

    ``hazard_types`` forces which hazards appear (each at most once per free slot); by default a
    random selection of ``settings.hazards`` from HAZARD_TYPES.
    """
    rng = np.random.default_rng(seed)
    style = str(rng.choice(list(STYLES)))
    (w_lo, w_hi), (c_lo, c_hi) = STYLES[style]
    plan = Plan(seed, rng, style, float(rng.uniform(c_lo, c_hi)), settings.cell_m)
    plan.hazard_poses = []
    wall = settings.wall_thickness_m
    width = rng.uniform(w_lo, w_hi)
    length = rng.uniform(*settings.main_length_m)
    main = plan.corridor((0.0, -width / 2, length, width / 2), axis=0, root_end=0)
    # Branches at junctions along the main corridor, each going up (+y) or down (-y).
    n_branches = int(rng.integers(settings.branches[0], settings.branches[1] + 1))
    xs = np.sort(rng.choice(np.arange(4.0, length - 4.0, 4.5), size=min(n_branches, int((length - 8) // 4.5)), replace=False))
    junctions = []
    for x in xs:
        bw = min(rng.uniform(1.7, max(1.8, w_hi)), width) if style != "hall" else rng.uniform(2.0, 3.2)
        blen = rng.uniform(*settings.branch_length_m)
        side = 1 if rng.random() < 0.5 else -1
        if side > 0:
            rect = (x - bw / 2, width / 2, x + bw / 2, width / 2 + blen)
        else:
            rect = (x - bw / 2, -width / 2 - blen, x + bw / 2, -width / 2)
        if any(overlaps((rect[0] - wall - 0.5, rect[1], rect[2] + wall + 0.5, rect[3]), r) for r, _ in plan.rects[1:]):
            continue
        branch = plan.corridor(rect, axis=1, root_end=0 if side > 0 else 1)
        plan.arms.append((branch, 0.0))
        junctions.append(x)
    # The two halves of the main corridor, seen from its middle, are arms too (beyond the last junction).
    mid = length / 2
    low_arm = Corridor((0.0, -width / 2, mid, width / 2), 0, 1, main.region)
    high_arm = Corridor((mid, -width / 2, length, width / 2), 0, 0, main.region)
    low_free = mid - (min(junctions) - 1.5) if junctions else 2.0
    high_free = (max(junctions) + 1.5) - mid if junctions else 2.0
    plan.arms += [(low_arm, max(low_free, 1.0)), (high_arm, max(high_free, 1.0))]
    for c in list(plan.corridors):
        for side in (1, -1):
            for _ in range(2):
                plan.room_beside(c, side, wall)
    room_rects = [(r, reg) for r, reg in plan.rects if plan.regions[reg].kind == "room"]

    if hazard_types is None:
        n = int(rng.integers(settings.hazards[0], settings.hazards[1] + 1))
        hazard_types = [str(k) for k in rng.choice(HAZARD_TYPES, size=min(n, len(HAZARD_TYPES)),
                                                    replace=not settings.distinct_hazards)]
    start = (1.2, 0.0, 0.0)
    # Corridor hazards first (they need a free arm), then the free-standing ones.
    order = sorted(hazard_types, key=lambda k: k not in CORRIDOR_HAZARDS)
    for kind in order:
        if kind in CORRIDOR_HAZARDS:
            arms = [(a, f) for a, f in plan.arms if not a.blocked and a.length_m - f > 4.5]
            if not arms:
                continue
            arm, first = arms[int(rng.integers(len(arms)))]
            if kind == "dead_end":
                along = arm.length_m
            elif kind == "stairs_down":
                along = max(first + 2.5, arm.length_m - rng.uniform(3.5, 5.0))
            elif kind == "platform_edge":
                along = rng.uniform(first + 2.5, max(first + 2.6, arm.length_m - 4.0))
                if along + 3.8 > arm.length_m:
                    continue
            else:
                along = rng.uniform(first + 2.5, max(first + 2.6, arm.length_m - 0.5))
            at = arm.point(min(along, arm.length_m))
            if not _far_enough(plan, at, 2.5) or (kind != "dead_end" and np.hypot(at[0] - start[0], at[1]) < 4):
                continue
            h = place_across(plan, kind, arm, min(along, arm.length_m))
            plan.hazard_poses.append((arm.point(min(along, arm.length_m)), arm.outward_yaw))
            if kind == "dead_end":  # the end wall line, where the walls will be
                w = arm.width_m
                fwd = np.array([math.cos(arm.outward_yaw), math.sin(arm.outward_yaw)])
                left = np.array([-fwd[1], fwd[0]])
                plan.hazards[h].points = sample_segment(at + left * w / 2, at - left * w / 2)
        else:
            for _ in range(20):
                if room_rects and rng.random() < 0.3:
                    (x0, y0, x1, y1), _ = room_rects[int(rng.integers(len(room_rects)))]
                    if x1 - x0 < 1.6 or y1 - y0 < 1.6:
                        continue
                    at = np.array([rng.uniform(x0 + 0.8, x1 - 0.8), rng.uniform(y0 + 0.8, y1 - 0.8)])
                else:
                    c = plan.corridors[int(rng.integers(len(plan.corridors)))]
                    if settings.passage_m is None:
                        lateral = (c.width_m / 2 - 0.45) * rng.uniform(-0.8, 0.8)
                    else:  # off the middle just enough to leave the passage beside it
                        reach = OBJECT_REACH_M[kind]
                        off = 0.0 if reach is None else max(0.0, settings.passage_m + reach - c.width_m / 2)
                        lateral = (off + rng.uniform(0.0, 0.15)) * rng.choice([-1.0, 1.0])
                    at = c.point(rng.uniform(1.0, c.length_m - 1.0), lateral)
                if np.hypot(at[0] - start[0], at[1] - start[1]) > 4.0 and _far_enough(plan, at, 3.0):
                    place_object(plan, kind, at, rng.uniform(0, 2 * math.pi))
                    plan.hazard_poses.append(None)
                    break
    return plan.finish(f"sim-{seed:04d}", start)


def straight_corridor(seed: int, length_m: float = 20.0, width_m: float = 2.4,
                      hazards: list[tuple[str, float, float]] = ()) -> Building:
    """One straight corridor along +x from x = 0, centred on y = 0, with hazards placed exactly.

    ``hazards``: (type, x, y); corridor types (door, glass, stairs, ...) ignore y and close the
    corridor at x. For tests and benchmarks: no rooms, no windows, a fixed style.
    """
    rng = np.random.default_rng(seed)
    plan = Plan(seed, rng, "office", 2.7, 0.1)
    plan.hazard_poses = []
    ends = [x for kind, x, _ in hazards if kind == "dead_end"]
    length_m = min([length_m] + ends)  # a dead end is where the corridor stops
    corridor = plan.corridor((0.0, -width_m / 2, length_m, width_m / 2), axis=0, root_end=0)
    for kind, x, y in hazards:
        if kind in CORRIDOR_HAZARDS:
            h = place_across(plan, kind, corridor, min(x, length_m))
            plan.hazard_poses.append((corridor.point(min(x, length_m)), 0.0))
            corridor.blocked = False
            if kind == "dead_end":
                plan.hazards[h].points = sample_segment((length_m, width_m / 2), (length_m, -width_m / 2))
        else:
            place_object(plan, kind, np.array([x, y]), 0.0)
            plan.hazard_poses.append(None)
    building = plan.finish(f"corridor-{seed:04d}", (1.0, 0.0, 0.0))
    building.wall_window[:] = False
    building.lighting.sun = False
    return building
