"""How a person walks through a simulated building, as in the paper's data collection.

Free walking goes at 0.8 to 1.4 m/s along planned paths between far-apart places. Often the
walker instead heads for a hazard: walks to a spot about two metres in front of it, faces it,
approaches slowly, stops short of it, stands a moment and turns away. Now and then the walker
just stands still. Motion is integrated at ``dt_s`` with limited acceleration and turn rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from walkaid.data.sim.building import WALKER_CLEARANCE_M, Building, distance_to_blocked_m
from walkaid.data.sim.building import clearance_m as building_clearance_m  # the planner's own clearance_m is a number

PLAN_CELLS = 2  # planning grid cell = 2 building cells


@dataclass(frozen=True)
class WalkerSettings:
    """Speeds (m/s), distances (m), times (s) and rates of the simulated walker."""

    speed_mps: tuple[float, float] = (0.8, 1.4)
    approach_speed_mps: tuple[float, float] = (0.35, 0.6)
    stop_distance_m: tuple[float, float] = (0.3, 0.65)
    stand_s: tuple[float, float] = (0.7, 3.0)
    pause_per_s: float = 0.02
    hazard_visit_probability: float = 0.7
    accel_mps2: float = 0.8
    turn_rate_rps: float = 1.3
    dt_s: float = 1.0 / 30.0


@dataclass
class WalkerTrack:
    """The walker's state every ``dt_s``: arrays (T,) of time, position, heading, speed, yaw rate.

    ``mode`` (T,) says what the walker was doing: walk, approach, stand, turn.
    """

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    yaw_rate_rps: np.ndarray
    mode: np.ndarray

    def at(self, t_s: float) -> int:
        """Index of the state at or just before ``t_s``."""
        return int(np.clip(np.searchsorted(self.t_s, t_s + 1e-9) - 1, 0, len(self.t_s) - 1))


def wrap_angle_rad(angle_rad: float) -> float:
    """``angle_rad`` brought into [-pi, pi]."""
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


class Planner:
    """Paths on a coarse grid of places with enough clearance for a person.

    ``walkable`` (H, W) bool says where the walker believes it can go: by default the building's
    own (every hazard known, as a sighted walker sees them). Paths keep ``clearance_m`` from
    everything not walkable.
    """

    def __init__(self, building: Building, walkable: np.ndarray | None = None, clearance_m: float = WALKER_CLEARANCE_M):
        self.b = building
        clear = building_clearance_m(building) if walkable is None else distance_to_blocked_m(walkable, building.cell_m)
        self.clear_m = clear
        h, w = (clear.shape[0] // PLAN_CELLS) * PLAN_CELLS, (clear.shape[1] // PLAN_CELLS) * PLAN_CELLS
        pooled = clear[:h, :w].reshape(h // PLAN_CELLS, PLAN_CELLS, w // PLAN_CELLS, PLAN_CELLS).min(axis=(1, 3))
        self.pooled_m = pooled
        self.ok = pooled >= clearance_m
        self.cell_m = building.cell_m * PLAN_CELLS

    def cell(self, xy) -> tuple[int, int]:
        col = int((xy[0] - self.b.origin[0]) / self.cell_m)
        row = int((xy[1] - self.b.origin[1]) / self.cell_m)
        return (min(max(row, 0), self.ok.shape[0] - 1), min(max(col, 0), self.ok.shape[1] - 1))

    def centre(self, cell) -> np.ndarray:
        return np.array([self.b.origin[0] + (cell[1] + 0.5) * self.cell_m, self.b.origin[1] + (cell[0] + 0.5) * self.cell_m])

    def nearest_ok(self, xy) -> tuple[int, int] | None:
        r, c = self.cell(xy)
        for radius in range(0, 8):
            rows, cols = np.nonzero(self.ok[max(r - radius, 0): r + radius + 1, max(c - radius, 0): c + radius + 1])
            if len(rows):
                k = np.argmin((rows + max(r - radius, 0) - r) ** 2 + (cols + max(c - radius, 0) - c) ** 2)
                return int(rows[k] + max(r - radius, 0)), int(cols[k] + max(c - radius, 0))
        return None

    def distances(self, start) -> np.ndarray:
        """Steps (8-connected) from ``start`` to every reachable cell, -1 elsewhere."""
        dist = np.full(self.ok.shape, -1, np.int32)
        dist[start] = 0
        front = np.zeros(self.ok.shape, np.uint8)
        front[start] = 1
        seen = front.astype(bool)
        kernel = np.ones((3, 3), np.uint8)
        step = 0
        while True:
            step += 1
            grown = cv2.dilate(front, kernel).astype(bool) & self.ok & ~seen
            if not grown.any():
                return dist
            dist[grown] = step
            seen |= grown
            front = grown.astype(np.uint8)

    def path(self, dist: np.ndarray, goal) -> np.ndarray:
        """World waypoints (K, 2) from the start of ``dist`` to ``goal``, shortcut where clear."""
        cells = [goal]
        r, c = goal
        while dist[r, c] > 0:
            best = None
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < dist.shape[0] and 0 <= cc < dist.shape[1] and dist[rr, cc] == dist[r, c] - 1:
                        if best is None or (dr == 0 or dc == 0):
                            best = (rr, cc)
            r, c = best
            cells.append((r, c))
        points = np.array([self.centre(x) for x in cells[::-1]])
        # String pulling: keep a waypoint only where the straight line would leave the clear cells.
        keep = [0]
        i = 0
        while i < len(points) - 1:
            j = len(points) - 1
            while j > i + 1 and not self._clear(points[i], points[j]):
                j -= 1
            keep.append(j)
            i = j
        return points[keep]

    def _clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        n = max(2, int(np.linalg.norm(b - a) / (self.cell_m * 0.5)))
        for p in a + np.linspace(0, 1, n)[:, None] * (b - a):
            if not self.ok[self.cell(p)]:
                return False
        return True


def simulate_walker(building: Building, seconds: float, seed: int,
                    settings: WalkerSettings = WalkerSettings()) -> WalkerTrack:
    """The walker's track through ``building`` for ``seconds``, reproducible from ``seed``."""
    return Walker(building, seed, settings).run(seconds)


class Walker:
    """The walker's motion and plans, stepped by :meth:`run`; the wearer (``wearer.py``) walks as one."""

    def __init__(self, building: Building, seed: int, settings: WalkerSettings):
        self.b, self.s = building, settings
        self.rng = np.random.default_rng(seed)
        self.planner = Planner(building)
        self.x, self.y, self.yaw = building.start
        self.v = 0.0
        self.w = 0.0
        self.cruise = self.rng.uniform(*settings.speed_mps)
        self.last_hazard = -1
        self.hazard_points = [h.points for h in building.hazards]
        self.wall_points = building.wall_points()[0]

    # -- legs
    def _plan_leg(self):
        """(waypoints, hazard index or -1, approach pose) for the next leg, or None."""
        start = self.planner.nearest_ok((self.x, self.y))
        if start is None:
            return None
        dist = self.planner.distances(start)
        rng = self.rng
        if rng.random() < self.s.hazard_visit_probability:
            options = []
            for i, h in enumerate(self.b.hazards):
                if i == self.last_hazard:
                    continue
                for pose in h.approaches:
                    cell = self.planner.cell(pose[:2])
                    if dist[cell] > 3:
                        options.append((i, pose, cell))
            if options:
                i, pose, cell = options[int(rng.integers(len(options)))]
                return self.planner.path(dist, cell), i, pose
        step_m = self.planner.cell_m
        far = np.argwhere((dist * step_m > 6.0) & (dist * step_m < 25.0))
        if len(far) == 0:
            far = np.argwhere(dist > 2)
        if len(far) == 0:
            return None
        goal = tuple(far[int(rng.integers(len(far)))])
        return self.planner.path(dist, goal), -1, None

    # -- motion
    def _step(self, v_target: float, w_target: float, decel_mps2: float | None = None) -> None:
        dt, s = self.s.dt_s, self.s
        decel_mps2 = 1.2 * s.accel_mps2 if decel_mps2 is None else decel_mps2
        dv = np.clip(v_target - self.v, -decel_mps2 * dt, s.accel_mps2 * dt)
        self.v = max(0.0, self.v + dv)
        w_target = float(np.clip(w_target, -s.turn_rate_rps, s.turn_rate_rps))
        self.w += float(np.clip(w_target - self.w, -4.0 * dt, 4.0 * dt))
        self.yaw = wrap_angle_rad(self.yaw + self.w * dt)
        self.x += self.v * math.cos(self.yaw) * dt
        self.y += self.v * math.sin(self.yaw) * dt

    def _ahead_m(self, points: np.ndarray) -> float:
        """Distance to ``points`` straight ahead within shoulder width (inf if none)."""
        c, si = math.cos(self.yaw), math.sin(self.yaw)
        rx, ry = points[:, 0] - self.x, points[:, 1] - self.y
        f, l = rx * c + ry * si, -rx * si + ry * c
        lane = (f > 0) & (np.abs(l) < 0.4)
        return float(f[lane].min()) if lane.any() else math.inf

    def run(self, seconds: float) -> WalkerTrack:
        rows = []
        t = 0.0
        dt = self.s.dt_s
        mode = "walk"
        leg = None
        stand_until = 0.0
        turn_to = 0.0
        stop_m = 0.5
        progress_t, progress_xy = 0.0, (self.x, self.y)
        approach_speed = 0.5
        while t <= seconds + dt:
            v_t, w_t = 0.0, 0.0
            if mode == "walk":
                if leg is None:
                    leg = self._plan_leg()
                    self.cruise = self.rng.uniform(*self.s.speed_mps)
                    progress_t, progress_xy = t, (self.x, self.y)
                    if leg is None:
                        mode, stand_until = "stand", t + 2.0
                if leg is not None:
                    path, hazard, pose = leg
                    v_t, w_t, done, remaining = self._pursue(path)
                    if hazard >= 0 and remaining < 2.0:
                        v_t = min(v_t, max(approach_speed, self.cruise * remaining / 2.0))
                    if done:
                        if hazard >= 0:
                            mode = "face"
                            turn_to = pose[2]
                            stop_m = self.rng.uniform(*self.s.stop_distance_m)
                            approach_speed = self.rng.uniform(*self.s.approach_speed_mps)
                        else:
                            leg = None
                    elif self.rng.random() < self.s.pause_per_s * dt:
                        mode, stand_until = "pause", t + self.rng.uniform(*self.s.stand_s)
                    elif t - progress_t > 8.0:
                        if math.dist(progress_xy, (self.x, self.y)) < 1.0:
                            leg = None  # stuck: plan again
                        progress_t, progress_xy = t, (self.x, self.y)
            elif mode == "pause":
                if t >= stand_until and self.v < 0.05:
                    mode = "walk"
            elif mode == "face":
                err = wrap_angle_rad(turn_to - self.yaw)
                v_t, w_t = min(self.v, approach_speed), 2.5 * err
                if abs(err) < 0.08:
                    mode = "approach"
            elif mode == "approach":
                hazard = leg[1]
                gap = min(self._ahead_m(self.hazard_points[hazard]), self._ahead_m(self.wall_points)) - stop_m
                if not math.isfinite(gap):
                    gap = float(np.linalg.norm(self.hazard_points[hazard] - [self.x, self.y], axis=1).min()) - stop_m - 0.3
                # Slow down in proportion to the gap left, so the stop is gentle and short of it.
                v_t = float(np.clip(1.1 * gap, 0.0, approach_speed))
                w_t = 0.0
                if gap < 0.02 or (gap < 0.15 and self.v < 0.05):
                    v_t = 0.0
                    if self.v < 0.02:
                        mode, stand_until = "stand", t + self.rng.uniform(*self.s.stand_s)
                        self.last_hazard = hazard
            elif mode == "stand":
                if t >= stand_until:
                    mode = "turn"
                    turn_to = wrap_angle_rad(self.yaw + self.rng.choice([-1, 1]) * self.rng.uniform(2.1, 3.14))
            elif mode == "turn":
                err = wrap_angle_rad(turn_to - self.yaw)
                w_t = 2.5 * err
                if abs(err) < 0.1:
                    mode, leg = "walk", None
            rows.append((t, self.x, self.y, self.yaw, self.v, self.w, mode))
            self._step(v_t, w_t)
            t += dt
        cols = list(zip(*rows))
        return WalkerTrack(*(np.array(c, float) for c in cols[:6]), mode=np.array(cols[6]))

    def _pursue(self, path: np.ndarray):
        """Pure pursuit along ``path``: (speed target, yaw-rate target, done, metres left)."""
        here = np.array([self.x, self.y])
        seg_start = path[:-1]
        seg = path[1:] - seg_start
        length = np.linalg.norm(seg, axis=1)
        safe = np.maximum(length, 1e-6)
        s = np.clip(np.einsum("ij,ij->i", here - seg_start, seg) / safe**2, 0, 1)
        closest = seg_start + s[:, None] * seg
        k = int(np.argmin(np.linalg.norm(closest - here, axis=1)))
        along = float(np.sum(length[:k]) + s[k] * length[k])
        total = float(length.sum())
        remaining = total - along
        look = min(total, along + 0.6)
        cum = np.concatenate([[0.0], np.cumsum(length)])
        j = int(np.clip(np.searchsorted(cum, look) - 1, 0, len(seg) - 1))
        target = seg_start[j] + seg[j] * (look - cum[j]) / safe[j]
        err = wrap_angle_rad(math.atan2(target[1] - self.y, target[0] - self.x) - self.yaw)
        done = remaining < 0.15 or (remaining < 0.4 and np.linalg.norm(path[-1] - here) < 0.3)
        # Slow down for sharp turns, never below half the cruising speed while walking on.
        v = self.cruise * max(0.5, math.cos(min(abs(err), math.pi / 2)))
        if abs(err) > 1.2:
            v = 0.3 * self.cruise
        return v, 2.5 * err, done, remaining
