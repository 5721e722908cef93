import numpy as np

from walkaid.data.sim.generate import generate_building, straight_corridor
from walkaid.data.sim.walker import WalkerSettings, simulate_walker


def test_speeds_stay_in_range_and_free_walking_is_brisk():
    building = generate_building(5)
    track = simulate_walker(building, 40.0, seed=5)
    s = WalkerSettings()
    assert track.speed_mps.min() >= 0.0 and track.speed_mps.max() <= s.speed_mps[1] + 1e-9
    walking = track.mode == "walk"
    # While walking on (not approaching, turning or standing) the pace is mostly cruising speed.
    assert np.median(track.speed_mps[walking]) >= s.speed_mps[0] * 0.95
    row, col = building.cell_of(np.stack([track.x_m, track.y_m], axis=1))
    assert building.free[row, col].all()  # never inside a wall


def test_walker_slows_and_stops_in_front_of_a_hazard():
    building = straight_corridor(seed=2, length_m=30.0, width_m=2.4, hazards=[("box", 12.0, 0.0)])
    box = building.hazards[0].points
    settings = WalkerSettings(hazard_visit_probability=1.0, pause_per_s=0.0)
    track = simulate_walker(building, 30.0, seed=2, settings=settings)
    gap = np.array([np.linalg.norm(box - [x, y], axis=1).min() for x, y in zip(track.x_m, track.y_m)])
    assert gap.min() > 0.2  # never touches it
    stand = np.flatnonzero(track.mode == "stand")
    assert len(stand) > 0
    first = stand[0]
    assert gap[first] < 1.0 and track.speed_mps[first] < 0.05
    # In the last metre and a half before the stop the walker slows down, never speeding up.
    approach = np.flatnonzero((track.mode == "approach") & (np.arange(len(gap)) < first))
    assert len(approach) > 10
    speeds = track.speed_mps[approach[-30:]]
    assert speeds[-1] < speeds[0] and np.all(np.diff(speeds) <= 1e-9)
    assert track.speed_mps[approach].max() <= settings.approach_speed_mps[1] + 1e-9
    # After standing it turns away.
    turn = np.flatnonzero(track.mode == "turn")
    assert len(turn) and turn[0] > first
    heading_change = abs(np.angle(np.exp(1j * (track.yaw_rad[turn[-1]] - track.yaw_rad[first]))))
    assert heading_change > 1.5


def test_walks_are_reproducible_from_the_seed():
    building = generate_building(7)
    a = simulate_walker(building, 15.0, seed=7)
    b = simulate_walker(building, 15.0, seed=7)
    c = simulate_walker(building, 15.0, seed=8)
    assert np.array_equal(a.x_m, b.x_m) and np.array_equal(a.mode, b.mode)
    assert not np.array_equal(a.x_m, c.x_m)
