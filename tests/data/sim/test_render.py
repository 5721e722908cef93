import numpy as np
import pytest

from walkaid.data.sim.generate import straight_corridor
from walkaid.data.sim.camera import FisheyeLens
from walkaid.data.sim.render import CameraPose, Renderer, RenderSettings

QUIET = RenderSettings(noise_std=0.0, blur=False)


def _frame(hazards, pose, size=96, **kw):
    building = straight_corridor(seed=4, length_m=20.0, hazards=hazards)
    return Renderer(building, FisheyeLens(size), settings=QUIET, **kw).render(pose, with_depth=True)


def test_outside_the_image_circle_is_black_and_inside_is_lit():
    image, _ = _frame([], CameraPose(2.0, 0.0, 1.0, 0.0))
    assert image[0, 0].max() == 0 and image[-1, -1].max() == 0
    assert image[48, 48].mean() > 10


def test_depth_straight_ahead_is_the_distance_to_the_end_wall():
    _, depth = _frame([], CameraPose(2.0, 0.0, 1.0, 0.0), size=64)
    centre = depth[31:33, 31:33].mean()
    assert centre == pytest.approx(18.0, rel=0.03)
    # Looking down at the floor: depth = height / sin(angle below the horizon).
    bottom = depth[60, 32]
    assert 1.0 < bottom < 1.6


def test_a_close_hazard_fills_the_lower_centre_of_the_view():
    pose = CameraPose(3.0, 0.0, 1.0, 0.0)
    free, _ = _frame([], pose)
    blocked, _ = _frame([("box", 3.75, 0.0)], pose)
    changed = np.abs(free.astype(int) - blocked.astype(int)).sum(axis=2) > 12
    rows, cols = np.nonzero(changed)
    assert 0.03 < changed.mean() < 0.3  # the box, not the whole picture
    assert rows.mean() > 48 and abs(cols.mean() - 48) < 10  # below the centre, in the middle


def test_a_hazard_on_the_left_shows_on_the_left_of_the_image():
    pose = CameraPose(3.0, 0.0, 1.0, 0.0)
    free, _ = _frame([], pose)
    left, _ = _frame([("pole", 4.5, 0.6)], pose)
    cols = np.nonzero(np.abs(free.astype(int) - left.astype(int)).sum(axis=2) > 12)[1]
    assert 20 < len(cols) < 0.2 * 96 * 96 and cols.mean() < 42


def _floor_edge_row(image):
    """The first row below the centre, in the centre columns, where the (brighter) floor begins."""
    column = image[:, image.shape[1] // 2 - 1:image.shape[1] // 2 + 1].astype(int).sum(axis=(1, 2)) / 2
    centre = image.shape[0] // 2
    wall, floor = column[centre], column[-8]  # the end wall just below the axis, the floor near the bottom
    assert floor > wall + 40  # the two are told apart by brightness
    return centre + int(np.argmax(column[centre:] > (wall + floor) / 2))


def test_a_lower_camera_sees_the_horizon_of_the_floor_lower_down():
    """The floor's edge against the end wall (8 m ahead) rises towards the centre as the camera drops.

    Equidistant lens: the edge, atan(h / 8 m) below the axis, lands f * atan(h / 8) px below the
    centre (f = 32 / (pi / 2) px per radian at 64 px): 3.3 px for h = 1.3 m, 1.2 px for 0.46 m.
    """
    high, _ = _frame([], CameraPose(12.0, 0.0, 1.3, 0.0), size=64)
    low, _ = _frame([], CameraPose(12.0, 0.0, 0.46, 0.0), size=64)
    f = 32 / (np.pi / 2)
    for image, height_m in ((high, 1.3), (low, 0.46)):
        expected = 32 + f * np.arctan(height_m / 8.0)  # v of the edge; pixel i covers [i, i + 1)
        assert abs(_floor_edge_row(image) - expected) <= 1.0
    assert _floor_edge_row(low) < _floor_edge_row(high)  # nearer the centre (row 32) for the lower camera


def test_rendering_is_deterministic():
    a, da = _frame([("person", 6.0, 0.2)], CameraPose(2.0, 0.1, 1.0, 0.1))
    b, db = _frame([("person", 6.0, 0.2)], CameraPose(2.0, 0.1, 1.0, 0.1))
    assert np.array_equal(a, b) and np.array_equal(da, db)
