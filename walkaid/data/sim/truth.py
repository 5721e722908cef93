"""Per-frame ground truth: is the walking corridor ahead free, and where is the nearest hazard.

The corridor is a strip in front of the walker, ``corridor_width_m`` wide (shoulders plus a
margin), along its heading. Any hazard point inside it within ``distance_m`` (the warning
horizon, :mod:`walkaid.horizon`) makes the frame not traversable, and so does any wall inside
it: a wall met head-on is a dead end, while walls alongside stay out of the corridor.

``corridor_distance_m`` is how far ahead the nearest thing in the corridor is, up to
``corridor_lookahead_m`` (None beyond), so that scores can recompute the label for another
horizon and leave out frames near it. The reported hazard is that nearest thing in the
corridor; when the corridor is free that far, the nearest hazard ahead (within ``lookahead_m``
and ``sector_deg`` either side, in line of sight), or none. Bearings are positive to the
walker's left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from walkaid.data.sim.building import Building
from walkaid.data.walk import TruthRow
from walkaid.horizon import CORRIDOR_LOOKAHEAD_M, CORRIDOR_WIDTH_M, HORIZON_M


@dataclass(frozen=True)
class TruthSettings:
    """What counts as "not traversable" (``distance_m``, ``corridor_width_m``) and what as "ahead"."""

    distance_m: float = HORIZON_M
    corridor_width_m: float = CORRIDOR_WIDTH_M
    corridor_lookahead_m: float = CORRIDOR_LOOKAHEAD_M
    lookahead_m: float = 5.0
    sector_deg: float = 60.0


class GroundTruth:
    """Labels frames of one building; :meth:`at` takes the walker's (not the swaying lens') pose."""

    def __init__(self, building: Building, settings: TruthSettings = TruthSettings()):
        self.building = building
        self.settings = settings
        hazard_points = [h.points for h in building.hazards]
        owners = [np.full(len(h.points), i) for i, h in enumerate(building.hazards)]
        wall_points, wall_owner = building.wall_points()
        n_h = len(building.hazards)
        self.ids = [h.id for h in building.hazards] + [f"wall-{i}" for i in range(len(building.wall_p0))]
        self.types = [h.type for h in building.hazards] + ["dead_end"] * len(building.wall_p0)
        self.points = np.concatenate(hazard_points + [wall_points]) if hazard_points else wall_points
        self.owner = np.concatenate(owners + [wall_owner + n_h]) if owners else wall_owner
        self.is_wall = self.owner >= n_h

    def _visible(self, x: float, y: float, p: np.ndarray) -> bool:
        line = np.array([x, y]) + np.linspace(0.0, 0.9, 24)[:, None] * (p - np.array([x, y]))
        row, col = self.building.cell_of(line)
        return bool(self.building.free[row, col].all())

    def at(self, x_m: float, y_m: float, yaw_rad: float) -> TruthRow:
        """The truth for a walker at (x, y) facing ``yaw_rad``."""
        s = self.settings
        c, si = math.cos(yaw_rad), math.sin(yaw_rad)
        rx, ry = self.points[:, 0] - x_m, self.points[:, 1] - y_m
        fwd = rx * c + ry * si
        left = -rx * si + ry * c
        dist = np.hypot(fwd, left)
        lane = np.abs(left) <= s.corridor_width_m / 2
        in_corridor = lane & (fwd > 0) & (fwd <= max(s.corridor_lookahead_m, s.distance_m))
        # Ties between a dead-end hazard and the wall it lies on go to the hazard.
        rank = fwd + 0.02 * self.is_wall
        if in_corridor.any():
            # What the walker would meet first; reported at its nearest point in the corridor.
            first = np.flatnonzero(in_corridor)[np.argmin(rank[in_corridor])]
            own = np.flatnonzero(in_corridor & (self.owner == self.owner[first]))
            i = own[np.argmin(dist[own])]
            return self._row(bool(fwd[first] > s.distance_m), i, dist[i], fwd[i], left[i], corridor_m=fwd[first])
        bearing = np.degrees(np.arctan2(left, fwd))
        ahead = (fwd > 0) & (dist <= s.lookahead_m)
        ahead &= np.where(self.is_wall, lane, np.abs(bearing) <= s.sector_deg)
        near = dist + 0.02 * self.is_wall
        for i in np.flatnonzero(ahead)[np.argsort(near[ahead])][:8]:
            if self.is_wall[i] or self._visible(x_m, y_m, self.points[i]):
                return self._row(True, i, dist[i], fwd[i], left[i])
        return TruthRow(traversable=True)

    def _row(self, traversable: bool, i: int, dist: float, fwd: float, left: float, corridor_m: float | None = None) -> TruthRow:
        owner = int(self.owner[i])
        return TruthRow(traversable=traversable, hazard_id=self.ids[owner], hazard_type=self.types[owner],
                        hazard_distance_m=round(float(dist), 3),
                        hazard_bearing_deg=round(float(math.degrees(math.atan2(left, fwd))), 2),
                        corridor_distance_m=None if corridor_m is None else round(float(corridor_m), 3))
