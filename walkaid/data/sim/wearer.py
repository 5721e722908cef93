"""How the aid's wearer walks: steadily along routes, finding hazards with the cane, not the eyes.

The sighted walker of :mod:`walkaid.data.sim.walker` (the training mode) sees hazards: it slows
near them, walks up to face them and approaches at half speed. The wearer cannot, so the
warning score is measured on this walker instead (the default for evaluation):

- it walks routes through the building (corridors, doorways, rooms) between far-apart places
  at one steady pace per walk, 1.0-1.4 m/s, slowing only for sharp turns;
- it plans with what it knows: the walls, and the hazards it has already touched. A hazard it
  has not touched changes nothing, until the cane finds it: then the wearer stops 0.3-0.5 m
  short of it within a step (a firm stop, ``stop_decel_mps2``), stands a moment, turns to the
  way round or back, and goes on (a cable it steps over, slowly);
- now and then it pauses.

The camera's gait sway is added by the renderer, as for the other walker.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from walkaid.data.sim.building import Building, clearance_m
from walkaid.data.sim.walker import Planner, Walker, WalkerSettings, WalkerTrack, wrap_angle_rad

# The cane sweeps the walker's width: obstacles within this half-width ahead are found.
CANE_HALF_WIDTH_M = 0.3
# Found by the cane, then stepped over rather than walked round.
STEP_OVER = ("cable",)


@dataclass(frozen=True)
class WearerSettings:
    """Pace (m/s), stop (m, m/s^2), stand and step-over (s, m, m/s), pause rate (per s) of the simulated wearer."""

    speed_mps: tuple[float, float] = (1.0, 1.4)
    stop_distance_m: tuple[float, float] = (0.3, 0.5)
    stop_decel_mps2: float = 3.0
    stand_s: tuple[float, float] = (0.6, 1.5)
    step_over_speed_mps: float = 0.25
    pause_per_s: float = 0.004
    goal_distance_m: tuple[float, float] = (12.0, 40.0)
    goal_end_margin_m: float = 3.0
    middle_clearance_m: float = 0.7
    squeeze_clearance_m: float = 0.45
    room_visit_probability: float = 0.15
    accel_mps2: float = 0.8
    turn_rate_rps: float = 2.0
    dt_s: float = 1.0 / 30.0


def simulate_wearer(building: Building, seconds: float, seed: int,
                    settings: WearerSettings = WearerSettings()) -> WalkerTrack:
    """The wearer's track through ``building`` for ``seconds``, reproducible from ``seed``."""
    return _Wearer(building, seed, settings).run(seconds)


class _Wearer(Walker):
    def __init__(self, building: Building, seed: int, settings: WearerSettings):
        motion = WalkerSettings(accel_mps2=settings.accel_mps2, turn_rate_rps=settings.turn_rate_rps, dt_s=settings.dt_s)
        super().__init__(building, seed, motion)
        self.w_settings = settings
        self.x, self.y, self.yaw = self._start()
        self.pace = float(self.rng.uniform(*settings.speed_mps))
        self.known = np.zeros(building.free.shape, bool)  # cells of hazards the cane has found
        self.planners = self._planners()
        points = [self.wall_points] + self.hazard_points
        self.obstacle_points = np.concatenate(points)
        self.obstacle_owner = np.concatenate([np.full(len(p), i - 1) for i, p in enumerate(points)])  # -1: a wall
        self.corridor_places = self._corridor_places()
        self.stepped_over: set[int] = set()

    def _corridor_places(self) -> np.ndarray:
        """Planning cells inside a corridor, at least ``goal_end_margin_m`` from its ends."""
        p, margin = self.planners[-1], self.w_settings.goal_end_margin_m
        rows, cols = np.indices(p.ok.shape)
        x = self.b.origin[0] + (cols + 0.5) * p.cell_m
        y = self.b.origin[1] + (rows + 0.5) * p.cell_m
        inside = np.zeros(p.ok.shape, bool)
        for c in self.b.corridors:
            x0, y0, x1, y1 = c.rect
            if c.axis == 0:
                inside |= (x >= x0 + margin) & (x <= x1 - margin) & (y >= y0) & (y <= y1)
            else:
                inside |= (y >= y0 + margin) & (y <= y1 - margin) & (x >= x0) & (x <= x1)
        return inside

    def _start(self) -> tuple[float, float, float]:
        """The middle of the main corridor, where every corridor hazard lies further out (see the building)."""
        x0, y0, x1, y1 = self.b.corridors[0].rect
        clear = clearance_m(self.b)
        xs = (x0 + x1) / 2 + np.arange(0.0, (x1 - x0) / 2, 0.2)
        for x in np.stack([xs, 2 * xs[0] - xs], axis=1).ravel():
            row, col = self.b.cell_of(np.array([x, (y0 + y1) / 2]))
            if clear[row, col] >= 0.6:
                return float(x), (y0 + y1) / 2, float(self.rng.choice([0.0, math.pi]))
        return self.b.start

    # -- what the wearer knows
    def _learn(self, hazard: int) -> None:
        """The cane found ``hazard``: plan around it from now on."""
        row, col = self.b.cell_of(self.hazard_points[hazard])
        grown = np.zeros_like(self.known)
        for dr in (-1, 0, 1):  # one cell around each boundary point, so the outline is closed
            for dc in (-1, 0, 1):
                grown[np.clip(row + dr, 0, grown.shape[0] - 1), np.clip(col + dc, 0, grown.shape[1] - 1)] = True
        self.known |= grown
        self.planners = self._planners()

    def _planners(self) -> tuple[Planner, Planner]:
        """Planners on what the wearer knows: wide clearance (down the middle), and enough to squeeze past."""
        walkable = self.b.free & ~self.known
        return (Planner(self.b, walkable, self.w_settings.middle_clearance_m),
                Planner(self.b, walkable, self.w_settings.squeeze_clearance_m))

    def _route(self):
        """Waypoints (K, 2) to a far place on a corridor's (or now and then a room's) middle line, or None.

        The place is any the wearer can reach, squeezing past what it knows if it must; the path
        keeps to the middle (the wide planner) where that reaches it.
        """
        wide, narrow = self.planners
        start = narrow.nearest_ok((self.x, self.y))
        if start is None:
            return None
        dist = narrow.distances(start)
        start_wide = wide.nearest_ok((self.x, self.y))
        dist_wide = wide.distances(start_wide) if start_wide is not None else np.full_like(dist, -1)
        pooled = narrow.pooled_m
        padded = np.pad(pooled, 1, mode="edge")
        neighbours = np.max([padded[1 + dr: 1 + dr + pooled.shape[0], 1 + dc: 1 + dc + pooled.shape[1]]
                             for dr in (-1, 0, 1) for dc in (-1, 0, 1)], axis=0)
        middle = narrow.ok & (pooled >= neighbours - 1e-6)  # the middle of corridors and rooms
        room = self.rng.random() < self.w_settings.room_visit_probability
        places = ~self.corridor_places if room else self.corridor_places
        lo, hi = self.w_settings.goal_distance_m
        metres = dist * narrow.cell_m
        goals = np.argwhere(middle & places & (dist > 0) & (metres >= lo) & (metres <= hi))
        if len(goals) == 0:
            goals = np.argwhere(narrow.ok & (dist > 2))
        if len(goals) == 0:
            return None
        paths = []
        for k in self.rng.integers(len(goals), size=4):
            goal = tuple(goals[k])
            paths.append(wide.path(dist_wide, goal) if dist_wide[goal] >= 0 else narrow.path(dist, goal))
        # Of a few places, the one that needs the least turning: a person walks on rather than back.
        return min(paths, key=self._turn_needed)

    def _ahead(self, points: np.ndarray, half_width_m: float = 0.4) -> bool:
        """Whether any of ``points`` is still ahead of the walker within ``half_width_m`` either side."""
        c, si = math.cos(self.yaw), math.sin(self.yaw)
        rx, ry = points[:, 0] - self.x, points[:, 1] - self.y
        return bool(np.any((rx * c + ry * si > -0.1) & (np.abs(-rx * si + ry * c) < half_width_m)))

    def _turn_needed(self, path: np.ndarray) -> float:
        """How far (rad) the walker must turn to set off along ``path``."""
        ahead = path[min(1, len(path) - 1)] - np.array([self.x, self.y])
        return abs(wrap_angle_rad(math.atan2(ahead[1], ahead[0]) - self.yaw)) if np.hypot(*ahead) > 1e-6 else 0.0

    def _cane(self) -> tuple[float, int]:
        """Distance to the nearest obstacle straight ahead within the cane's sweep, and its hazard (-1 wall)."""
        c, si = math.cos(self.yaw), math.sin(self.yaw)
        rx, ry = self.obstacle_points[:, 0] - self.x, self.obstacle_points[:, 1] - self.y
        f, l = rx * c + ry * si, -rx * si + ry * c
        lane = (f > 0) & (np.abs(l) < CANE_HALF_WIDTH_M) & ~np.isin(self.obstacle_owner, list(self.stepped_over))
        if not lane.any():
            return math.inf, -1
        i = np.flatnonzero(lane)[np.argmin(f[lane])]
        return float(f[i]), int(self.obstacle_owner[i])

    # -- the walk
    def run(self, seconds: float) -> WalkerTrack:
        ws = self.w_settings
        rows = []
        t, dt = 0.0, ws.dt_s
        mode, path, until = "turn", None, 0.0
        stop_m = float(self.rng.uniform(*ws.stop_distance_m))
        progress_t, progress_xy = 0.0, (self.x, self.y)
        found = -1
        while t <= seconds + dt:
            v_t, w_t, decel = 0.0, 0.0, None
            if path is None and mode in ("walk", "turn"):
                path = self._route()
                self.cruise = float(np.clip(self.pace + self.rng.normal(0, 0.03), *ws.speed_mps))
                progress_t, progress_xy = t, (self.x, self.y)
                if path is None:
                    mode, until = "stand", t + 2.0
            if mode == "turn" and path is not None:
                # Turn on the spot towards the route before walking it.
                _, w_t, _, _ = self._pursue(path)
                if abs(w_t) < 2.5 * 0.25:  # _pursue steers at 2.5 x the heading error
                    mode = "walk"
            elif mode == "walk" and path is not None:
                v_t, w_t, done, _ = self._pursue(path)
                if done:
                    path, mode = None, "turn"
                elif self.rng.random() < ws.pause_per_s * dt:
                    mode, until, found = "pause", t + self.rng.uniform(*ws.stand_s), -1
                elif t - progress_t > 10.0:
                    if math.dist(progress_xy, (self.x, self.y)) < 1.5:
                        path, mode = None, "turn"  # stuck: plan again
                    progress_t, progress_xy = t, (self.x, self.y)
            elif mode == "step":
                # Over (or along) the cable with care until it is behind, then on at the walking pace.
                v_t, w_t, _, _ = self._pursue(path)
                v_t = min(v_t, ws.step_over_speed_mps)
                if not self._ahead(self.hazard_points[found]):
                    mode = "walk"
                    self.stepped_over.discard(found)  # met again, the cane finds it again
            elif mode in ("stand", "pause"):
                v_t, decel = 0.0, ws.stop_decel_mps2
                if t >= until:
                    if mode == "stand":
                        stop_m = float(self.rng.uniform(*ws.stop_distance_m))
                        if found >= 0 and self.b.hazards[found].type in STEP_OVER and path is not None:
                            self.stepped_over.add(found)
                            mode = "step"
                        else:
                            if found >= 0:
                                self._learn(found)
                            path, mode = None, "turn"
                    else:
                        mode = "walk"
            if mode in ("walk", "turn") and self.v > 0:
                gap, owner = self._cane()
                if gap - stop_m <= self.v ** 2 / (2 * ws.stop_decel_mps2) + 0.02:
                    # The cane found something: a firm stop short of it.
                    v_t, decel = 0.0, ws.stop_decel_mps2
                    if self.v < 0.03:
                        mode, until, found = "stand", t + self.rng.uniform(*ws.stand_s), owner
            rows.append((t, self.x, self.y, self.yaw, self.v, self.w, mode))
            self._step(v_t, w_t, decel)
            t += dt
        cols = list(zip(*rows))
        return WalkerTrack(*(np.array(c, float) for c in cols[:6]), mode=np.array(cols[6]))
