import pytest

from walkaid.data.sim.generate import straight_corridor
from walkaid.data.sim.truth import GroundTruth, TruthSettings
from walkaid.horizon import HORIZON_M


def _truth(hazards, **settings):
    building = straight_corridor(seed=3, length_m=20.0, width_m=2.4, hazards=hazards)
    return GroundTruth(building, TruthSettings(**settings))


def test_a_box_straight_ahead_at_half_a_metre_is_not_traversable():
    truth = _truth([("box", 6.0, 0.0)])
    box = truth.building.hazards[0]
    near_x = box.points[:, 0].min()
    row = truth.at(near_x - 0.5, 0.0, 0.0)
    assert not row.traversable
    assert row.hazard_type == "box" and row.hazard_id == box.id
    assert row.hazard_distance_m == pytest.approx(0.5, abs=0.03)


def test_an_empty_corridor_is_traversable():
    row = _truth([]).at(5.0, 0.0, 0.0)
    assert row.traversable and row.hazard_id is None


def test_the_same_box_beyond_the_horizon_is_traversable_but_its_distance_is_kept():
    truth = _truth([("box", 8.0, 0.0)])
    near_x = truth.building.hazards[0].points[:, 0].min()
    far = truth.at(near_x - (HORIZON_M + 0.5), 0.0, 0.0)
    assert far.traversable and far.hazard_type == "box"
    assert far.corridor_distance_m == pytest.approx(HORIZON_M + 0.5, abs=0.05)
    near = truth.at(near_x - (HORIZON_M - 0.5), 0.0, 0.0)
    assert not near.traversable and near.corridor_distance_m == pytest.approx(HORIZON_M - 0.5, abs=0.05)


def test_nothing_in_the_corridor_within_the_lookahead_leaves_no_corridor_distance():
    row = _truth([("box", 15.0, 0.0)]).at(2.0, 0.0, 0.0)  # 12.6 m ahead, beyond the 8 m lookahead
    assert row.traversable and row.corridor_distance_m is None


@pytest.mark.parametrize("side_m, sign", [(0.35, 1), (-0.35, -1)])
def test_bearing_is_positive_for_a_hazard_on_the_left(side_m, sign):
    truth = _truth([("pole", 6.0, side_m)])
    row = truth.at(5.4, 0.0, 0.0)
    assert not row.traversable and row.hazard_type == "pole"
    assert row.hazard_bearing_deg * sign > 5


def test_bearing_follows_the_walkers_heading():
    # Facing -x with the pole to the walker's left means the pole sits at negative y.
    truth = _truth([("pole", 4.0, -0.3)])
    row = truth.at(4.6, 0.0, 3.14159265)
    assert not row.traversable and row.hazard_bearing_deg > 5


def test_walls_alongside_do_not_count_but_a_wall_ahead_is_a_dead_end():
    truth = _truth([])
    # 0.5 m from the side wall, walking along it.
    assert truth.at(8.0, 0.7, 0.0).traversable
    end = truth.at(19.4, 0.0, 0.0)
    assert not end.traversable and end.hazard_type == "dead_end"
    assert end.hazard_distance_m == pytest.approx(0.6, abs=0.02)


@pytest.mark.parametrize("kind", ["stairs_down", "platform_edge", "door", "glass_wall", "dead_end"])
def test_corridor_hazards_ahead_are_not_traversable(kind):
    truth = _truth([(kind, 10.0, 0.0)])
    row = truth.at(9.3, 0.2, 0.0)
    assert not row.traversable and row.hazard_type == kind
    assert truth.at(10.0 - HORIZON_M - 0.5, 0.0, 0.0).traversable


def test_the_distance_setting_moves_the_threshold():
    """A box 3.5 m ahead: beyond a 2.5 m warning distance (traversable), within the default 4.5 m (not)."""
    truth = _truth([("box", 6.0, 0.0)], distance_m=2.5)
    near_x = truth.building.hazards[0].points[:, 0].min()
    assert not truth.at(near_x - 2.0, 0.0, 0.0).traversable
    assert truth.at(near_x - 3.5, 0.0, 0.0).traversable
    assert HORIZON_M == 4.5 and not _truth([("box", 6.0, 0.0)]).at(near_x - 3.5, 0.0, 0.0).traversable
