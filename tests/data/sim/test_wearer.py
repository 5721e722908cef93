"""The simulated wearer: a steady pace, no slowing for a hazard it has not touched, a cane stop short of it."""

import numpy as np
import pytest

from walkaid.data.sim.generate import generate_building, straight_corridor
from walkaid.data.sim.simulate import WEARER_BUILDING
from walkaid.data.sim.wearer import WearerSettings, simulate_wearer


@pytest.mark.parametrize("seed", [2, 3, 5])
def test_walks_into_a_hazard_at_full_pace_and_stops_short_of_it(seed):
    building = straight_corridor(seed=seed, length_m=40.0, width_m=2.4, hazards=[("box", 28.0, 0.0)])
    track = simulate_wearer(building, 40.0, seed)
    box = building.hazards[0].points
    gap = np.array([np.linalg.norm(box - [x, y], axis=1).min() for x, y in zip(track.x_m, track.y_m)])
    s = WearerSettings()
    first_stand = np.flatnonzero(track.mode == "stand")[0]
    at_1m = np.flatnonzero(gap[:first_stand] <= 1.0)[0]
    # At the 1 m line it still walks at its steady pace: it has not seen the box.
    assert s.speed_mps[0] - 0.05 <= track.speed_mps[at_1m] <= s.speed_mps[1] + 1e-9
    # The cane finds it: a stop within the stopping distance, never touching it.
    assert s.stop_distance_m[0] - 0.05 <= gap[first_stand] <= s.stop_distance_m[1] + 0.05
    assert gap.min() >= s.stop_distance_m[0] - 0.05
    # Then it turns and goes on at its pace again.
    later = np.arange(len(gap)) > first_stand
    assert np.any(later & (track.mode == "turn")) and track.speed_mps[later].max() >= s.speed_mps[0] - 0.05


def test_in_a_generated_building_it_walks_steadily_and_stays_inside():
    building = generate_building(9005, WEARER_BUILDING)
    track = simulate_wearer(building, 120.0, seed=9005)
    walking = (track.mode == "walk") & (np.abs(track.yaw_rate_rps) < 0.2)
    s = WearerSettings()
    assert s.speed_mps[0] - 0.05 <= np.median(track.speed_mps[walking]) <= s.speed_mps[1]
    row, col = building.cell_of(np.stack([track.x_m, track.y_m], axis=1))
    assert building.free[row, col].all()
    assert np.mean(track.mode == "walk") > 0.7  # it walks, rather than standing or turning on the spot


def test_the_wearer_is_reproducible_from_the_seed():
    """The same seed gives the same track; another seed another one (start, pace, route)."""
    building = generate_building(9003, WEARER_BUILDING)
    a, b = simulate_wearer(building, 20.0, seed=1), simulate_wearer(building, 20.0, seed=1)
    assert np.array_equal(a.x_m, b.x_m) and np.array_equal(a.mode, b.mode)
    c = simulate_wearer(building, 20.0, seed=2)
    assert not (np.array_equal(a.x_m, c.x_m) and np.array_equal(a.y_m, c.y_m))
