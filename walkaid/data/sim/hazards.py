"""Hazards: their types, and the render primitives each type is made of.

A free-standing hazard (box, clutter, pole, person, bag, cable) stands somewhere on the floor; a
corridor hazard (door, glass door or wall, stairs down, platform edge, dead end) closes a corridor
across its whole width. Each is added to a :class:`~walkaid.data.sim.floorplan.Plan` as boxes,
cylinders, glass panes or holes in the floor, with its boundary points for the ground truth.
"""

from __future__ import annotations

import math

import numpy as np

from walkaid.data.sim.building import Corridor, Pane, Pit, sample_circle, sample_polygon, sample_segment
from walkaid.data.sim.floorplan import Plan
from walkaid.data.sim.textures import Material, random_material

HAZARD_TYPES = (
    "box", "clutter", "pole", "person", "door", "dead_end", "glass_door", "glass_wall",
    "stairs_down", "platform_edge", "cable", "bag",
)
# Hazards that close a corridor across its whole width, or lie at a corridor's end.
CORRIDOR_HAZARDS = ("door", "glass_door", "glass_wall", "stairs_down", "platform_edge", "dead_end")
# The farthest each free-standing hazard reaches across from its centre (clutter's spread, a box's
# corner, a person's arms); a cable lies across the way and is stepped over, so it needs no passage.
OBJECT_REACH_M = {"box": 0.55, "clutter": 0.7, "pole": 0.15, "person": 0.35, "bag": 0.3, "cable": None}
SKIN_BGR = ((170, 190, 225), (120, 150, 200), (80, 110, 160), (50, 70, 110))


# --------------------------------------------------------------------------- hazards on the floor


def place_object(plan: Plan, kind: str, xy: np.ndarray, yaw: float) -> int:
    """A free-standing hazard (box, clutter, pole, person, bag, cable) centred at ``xy``."""
    rng = plan.hazard_rng
    h = plan.new_hazard(kind)
    footprints: list[np.ndarray] = []

    def box(centre, half, yaw_, z0, z1, material):
        footprints.append(sample_polygon(plan.add_box(h, centre, half, yaw_, z0, z1, material).corners()))

    def cylinder(centre, radius, z0, z1, material):
        plan.add_cylinder(h, centre, radius, z0, z1, material)
        footprints.append(sample_circle(centre, radius))

    if kind == "box":
        half = rng.uniform(0.15, 0.4, 2)
        top = rng.uniform(0.3, 0.9)
        m = plan.pool_material()
        box(xy, half, yaw, 0.0, top, m)
        if rng.random() < 0.35:
            box(xy + rng.normal(0, 0.03, 2), half * rng.uniform(0.6, 0.9), yaw + rng.normal(0, 0.2),
                top, top + rng.uniform(0.2, 0.5), plan.pool_material())
    elif kind == "clutter":
        for _ in range(int(rng.integers(3, 7))):
            at = xy + rng.uniform(-0.45, 0.45, 2)
            if rng.random() < 0.5:
                box(at, rng.uniform(0.06, 0.22, 2), rng.uniform(0, math.pi), 0.0, rng.uniform(0.1, 0.55),
                    plan.pool_material())
            else:
                cylinder(at, rng.uniform(0.05, 0.16), 0.0, rng.uniform(0.1, 0.65), plan.pool_material())
    elif kind == "pole":
        radius = rng.uniform(0.04, 0.14)
        top = plan.ceiling_m if rng.random() < 0.4 else rng.uniform(1.0, 2.2)
        cylinder(xy, radius, 0.0, top, plan.pool_material())
        if top < plan.ceiling_m and rng.random() < 0.5:  # a sign on top
            plan.add_box(h, xy, (0.03, rng.uniform(0.2, 0.35)), yaw + math.pi / 2, top - 0.1, top + 0.35,
                         plan.pool_material())
    elif kind == "person":
        scale = rng.uniform(0.85, 1.08)
        trousers, shirt = plan.pool_material(), plan.pool_material()
        skin = plan.material(Material("plain", SKIN_BGR[int(rng.integers(len(SKIN_BGR)))], 1.0, int(rng.integers(2**31))))
        c, s = math.cos(yaw), math.sin(yaw)
        side = np.array([-s, c])
        for leg in (-1, 1):
            cylinder(xy + leg * 0.1 * scale * side, 0.075 * scale, 0.0, 0.85 * scale, trousers)
        torso = plan.add_box(h, xy, (0.12 * scale, 0.22 * scale), yaw, 0.85 * scale, 1.45 * scale, shirt)
        footprints.append(sample_polygon(torso.corners()))
        plan.add_cylinder(h, xy, 0.05 * scale, 1.45 * scale, 1.52 * scale, skin)
        plan.add_cylinder(h, xy, 0.1 * scale, 1.52 * scale, 1.75 * scale, skin)
        for arm in (-1, 1):
            plan.add_cylinder(h, xy + arm * 0.27 * scale * side, 0.045 * scale, 0.8 * scale, 1.42 * scale, shirt)
    elif kind == "bag":
        m = plan.material(random_material(rng, ("fabric", "plain", "carpet"))) if rng.random() < 0.5 else plan.pool_material()
        box(xy, (rng.uniform(0.14, 0.24), rng.uniform(0.07, 0.14)), yaw, 0.0, rng.uniform(0.22, 0.42), m)
    elif kind == "cable":
        # A thin flex lying across the way, wiggling: a chain of thin low boxes.
        m = plan.pool_material() if rng.random() < 0.5 else plan.material(
            Material("plain", tuple(float(v) for v in rng.uniform(15, 60, 3)), 1.0, int(rng.integers(2**31))))
        length = rng.uniform(1.0, 2.0)
        across = yaw + math.pi / 2
        n = int(rng.integers(4, 8))
        offsets = np.cumsum(rng.normal(0, 0.06, n + 1))
        thick = rng.uniform(0.006, 0.012)
        height = rng.uniform(0.012, 0.025)
        c, s = math.cos(across), math.sin(across)
        along_dir, side_dir = np.array([c, s]), np.array([-s, c])
        pts = [xy + (t - length / 2) * along_dir + o * side_dir for t, o in zip(np.linspace(0, length, n + 1), offsets)]
        for a, b in zip(pts[:-1], pts[1:]):
            d = b - a
            box((a + b) / 2, (np.linalg.norm(d) / 2 + thick, thick), math.atan2(d[1], d[0]), 0.0, height, m)
    else:
        raise ValueError(f"not a free-standing hazard: {kind}")
    plan.set_points(h, footprints)
    return h


# --------------------------------------------------------------------------- hazards across corridors


def place_across(plan: Plan, kind: str, arm: Corridor, along_m: float) -> int:
    """A hazard that closes corridor ``arm`` at ``along_m`` from its root (or ends it)."""
    rng = plan.hazard_rng
    h = plan.new_hazard(kind)
    w = arm.width_m
    yaw = arm.outward_yaw
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    left = np.array([-fwd[1], fwd[0]])
    centre = arm.point(along_m)
    edge_l, edge_r = centre + left * w / 2, centre - left * w / 2
    ceiling = plan.ceiling_m
    points = [sample_segment(edge_l, edge_r)]
    wall = plan.regions[arm.region].wall
    if kind == "door":
        top = rng.uniform(2.0, 2.2)
        m, frame = plan.pool_material(), plan.pool_material()
        leaves = 2 if w > 1.7 else 1
        leaf_w = w / leaves
        for i in range(leaves):
            c = edge_r + left * (leaf_w * (i + 0.5))
            plan.add_box(h, c, (0.03, leaf_w / 2), yaw, 0.0, top, m)
            knob_side = 1 if (i == 0) == (leaves == 2) else -1
            knob = c + left * knob_side * (leaf_w / 2 - 0.12) - fwd * 0.05
            plan.add_box(h, knob, (0.02, 0.07), yaw, 0.98, 1.03, frame)
        for edge in (edge_l - left * 0.04, edge_r + left * 0.04) + ((centre,) if leaves == 2 else ()):
            plan.add_box(h, edge - fwd * 0.01, (0.045, 0.04), yaw, 0.0, top + 0.05, frame)
        plan.add_box(h, centre, (0.05, w / 2), yaw, top, ceiling + 0.1, wall)
    elif kind in ("glass_door", "glass_wall"):
        door = kind == "glass_door"
        top = rng.uniform(2.0, 2.3) if door else ceiling + 0.1
        frame = plan.pool_material()
        plan.panes.append(Pane(tuple(edge_r), tuple(edge_l), top, float(rng.uniform(0.1, 0.22)), frame,
                               w / 2 if door else float(rng.uniform(0.9, 1.6)), door, h))
        if door:
            plan.add_box(h, centre, (0.05, w / 2), yaw, top, ceiling + 0.1, wall)
    elif kind in ("stairs_down", "platform_edge"):
        stairs = kind == "stairs_down"
        if stairs:
            steps = int(rng.integers(6, 13))
            rise, run = rng.uniform(0.15, 0.18), rng.uniform(0.27, 0.32)
            length = arm.length_m - along_m  # to the end wall
            run = min(run, length / (steps + 1))
        else:
            steps, rise = 1, rng.uniform(1.0, 1.4)
            length = rng.uniform(2.5, 3.6)
            run = length
        far = centre + fwd * length
        xs = (edge_l[0], edge_r[0], far[0] + left[0] * w / 2, far[0] - left[0] * w / 2)
        ys = (edge_l[1], edge_r[1], far[1] + left[1] * w / 2, far[1] - left[1] * w / 2)
        rect = (min(xs), min(ys), max(xs), max(ys))
        axis = 0 if abs(fwd[0]) > 0.5 else 1
        direction = int(np.sign(fwd[axis]))
        tread = plan.pool_material()
        bottom = tread if stairs else plan.material(random_material(rng, ("concrete", "carpet", "plain")))
        plan.pits.append(Pit(rect, axis, direction, steps, float(rise), float(run), float(steps * rise), tread, bottom, h))
        if not stairs:  # two rails along the platform, lying on the track bed
            metal = plan.material(Material("plain", (70.0, 72.0, 80.0), 1.0, int(rng.integers(2**31))))
            for at in (0.4, 0.4 + 1.435):
                if at < length - 0.2:
                    plan.add_box(h, centre + fwd * at, (0.035, w / 2), yaw, -rise, -rise + 0.16, metal)
        corners = np.array([edge_r, edge_l, far + left * w / 2, far - left * w / 2])
        points = [sample_polygon(corners)]
    elif kind == "dead_end":
        pass  # the end wall itself; the renderer draws it as a wall
    else:
        raise ValueError(f"not a corridor hazard: {kind}")
    plan.set_points(h, points)
    arm.blocked = True
    return h
