import math

import numpy as np
import pytest

from walkaid.data.sim.camera import FisheyeLens, PixelRays, camera_to_walker, walker_to_camera


@pytest.mark.parametrize("azimuth_deg", [0, 37, 90, 180, 271])
def test_a_point_90_degrees_off_axis_lands_on_the_circle_edge(azimuth_deg):
    lens = FisheyeLens(size_px=200)
    a = math.radians(azimuth_deg)
    uv = lens.project(np.array([math.cos(a), math.sin(a), 0.0]))
    radius = math.hypot(uv[0] - lens.centre_px, uv[1] - lens.centre_px)
    assert radius == pytest.approx(lens.radius_px, abs=1e-6)


def test_equidistant_radius_grows_linearly_with_angle_off_axis():
    lens = FisheyeLens(size_px=256)
    radii = []
    for theta_deg in (0, 15, 30, 45, 60):
        t = math.radians(theta_deg)
        uv = lens.project(np.array([0.0, math.sin(t), math.cos(t)]))  # straight down in the image
        radii.append(uv[1] - lens.centre_px)
    assert np.allclose(np.diff(radii), radii[1], atol=1e-9) and radii[0] == pytest.approx(0.0)


def test_pixel_directions_project_back_to_their_pixels():
    lens = FisheyeLens(size_px=64)
    directions, inside = lens.pixel_directions()
    uv = lens.project(directions[inside])
    rows, cols = np.nonzero(inside)
    assert np.allclose(uv[:, 0], cols + 0.5, atol=1e-6) and np.allclose(uv[:, 1], rows + 0.5, atol=1e-6)
    assert inside.mean() == pytest.approx(math.pi / 4, abs=0.03)  # the image circle


def test_walker_frame_round_trip_and_pitch_direction():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(20, 3))
    assert np.allclose(walker_to_camera(camera_to_walker(d, 12.0), 12.0), d)
    # Pitching the lens up: the optical axis points up in the walker frame.
    axis = camera_to_walker(np.array([0.0, 0.0, 1.0]), 20.0)
    assert axis[2] == pytest.approx(math.sin(math.radians(20)))
    # The image's right side looks to the walker's right (negative left component).
    assert camera_to_walker(np.array([1.0, 0.0, 0.0]), 0.0)[1] == pytest.approx(-1.0)


def test_pixel_rays_below_the_centre_look_down():
    rays = PixelRays.build(FisheyeLens(size_px=32))
    below = rays.flat_index // 32 > 20
    assert (rays.tan_elevation[below] < 0).all()
