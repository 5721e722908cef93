"""walkaid.data.view_check: the verdict on a camera's first frames, on synthetic fisheye frames."""

import cv2
import numpy as np
import pytest

from walkaid.config import FisheyeConfig
from walkaid.data.fisheye import SURROUND_FRAMES, Preprocessor, View
from walkaid.data.view_check import look, verdict

PITCHED = View(70.0, 20.0)  # the shipped model's: 70 degrees, pitched 20 down


def lens_frames(h, w, radius, *, dark_below=None, vignette=0.0, seed=0):
    """SURROUND_FRAMES frames of a textured fisheye circle centred in an h x w frame, black outside it;
    ``dark_below``: the scene itself black below that row (a dark floor), inside the circle; ``vignette``: the
    rim darkened by that much (1 - vignette (r / radius)^2)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    r = np.hypot(xx - (w - 1) / 2, yy - (h - 1) / 2)
    gain = ((r <= radius) * (1 - vignette * (r / radius) ** 2))[..., None]
    frames = []
    for _ in range(SURROUND_FRAMES):
        image = (cv2.GaussianBlur(rng.integers(60, 255, (h, w, 3), dtype=np.uint8), (5, 5), 0) * gain).astype(np.uint8)
        if dark_below is not None:
            image[dark_below:] = 3
        frames.append(image)
    return frames


def judged(frames, cfg, view=View()):
    pre = Preprocessor(cfg, frames[0].shape[:2], 32, view=view)
    return verdict([look(f, cfg) for f in frames], pre.off_frame_share, cfg, "mono", frames[0].shape[:2])


@pytest.mark.parametrize("view", [View(), PITCHED])
def test_a_fisheye_with_its_own_circle_draws_no_verdict_even_on_a_dark_floor(view):
    assert judged(lens_frames(240, 320, 119.5), FisheyeConfig(), view).words is None
    # the scene black below the middle: the bright region is a half disc, whose fitted circle is no lens edge
    assert judged(lens_frames(240, 320, 119.5, dark_below=150), FisheyeConfig(), view).words is None


def test_a_radius_set_for_other_frames_is_a_fault_naming_the_measured_circle_whatever_part_the_model_reads():
    """Found by a review: with the shipped model's pitched view, a radius twice the lens's left the view inside the
    frame and no surround in it: the model read a magnified middle of the lens without a word."""
    frames = lens_frames(240, 320, 119.5)
    for view in (View(), PITCHED):
        said = judged(frames, FisheyeConfig(radius_px=240.0), view)
        assert said.fault and said.words.startswith("the fisheye circle in these frames measures centre (159.")
        assert ", radius 120.8 px, where the config places it at (159.5, 119.5), radius 240.0 px: set fisheye" in said.words
    assert not judged(frames, FisheyeConfig(radius_px=150.0), PITCHED).words  # within the tolerance: no verdict
    # a rim darkened by vignetting (found by a review: a real dual fisheye's rim hid its edge), and a wide frame
    # whose dark sides are the lens's own surround, under a radius 1.5 times the lens's
    assert judged(lens_frames(240, 320, 119.5, vignette=1.0), FisheyeConfig(radius_px=240.0), PITCHED).fault
    assert judged(lens_frames(180, 320, 89.5), FisheyeConfig(radius_px=135.0), PITCHED).fault


def test_frames_lit_outside_the_circle_are_a_fault():
    rng = np.random.default_rng(1)
    rectilinear = [cv2.GaussianBlur(rng.integers(60, 255, (240, 320, 3), dtype=np.uint8), (5, 5), 0) for _ in range(5)]
    said = judged(rectilinear, FisheyeConfig())
    assert said.fault and "of the frame outside the fisheye circle is lit" in said.words


def test_a_circle_the_sensor_cuts_is_a_warning_when_the_config_places_it_and_a_fault_when_it_does_not():
    """Found by a review: a 180-degree lens on a 16:9 sensor, its circle cut at top and bottom and set as find-circle
    measures it, was a fault for ever (32% of the whole lens outside the frame): the caregiver could do nothing."""
    frames = lens_frames(216, 384, 192.5)
    said = judged(frames, FisheyeConfig(radius_px=192.5))
    assert not said.fault and said.words.startswith("32% of the fisheye view the model reads lies outside the frame")
    assert "the frames' own circle is the configured one, so this camera's sensor cuts its circle" in said.words
    assert judged(frames, FisheyeConfig(radius_px=192.5), PITCHED).words is None  # the pitched view lies within it
    far = judged(frames, FisheyeConfig(radius_px=1000.0))
    assert far.fault and "px, radius 193.9 px, where the config places it at (191.5, 107.5), radius 1000.0 px" in far.words


def test_a_view_off_the_frame_whose_circle_cannot_be_measured_is_a_warning_not_a_fault():
    """Found by a review: a dark start (auto exposure) or a night scene left the circle unmeasured, and a camera set
    right whose sensor cuts its circle was a fault for the whole walk."""
    dark = [np.full((216, 384, 3), 2, np.uint8)] * SURROUND_FRAMES  # nothing to measure a circle on
    said = judged(dark, FisheyeConfig(radius_px=192.5))
    assert not said.fault and said.words.startswith("32% of the fisheye view the model reads lies outside the frame")
    assert "check the circle (walkaid dataset find-circle IMAGE measures it on a saved frame)" in said.words
    assert not verdict([], 0.32, FisheyeConfig(radius_px=192.5), "mono", (216, 384)).fault  # every first frame blind
    assert verdict([], 0.32, FisheyeConfig(radius_px=192.5), "mono", (216, 384)).words.startswith("32% of the")


def test_a_lamp_in_a_dark_scene_is_no_lens_edge_and_draws_no_verdict():
    """A night scene, black but for a lamp: the bright region is the lamp, and a circle fitted to it is no lens's edge
    (bright inside and dark outside all round), so a correctly set camera is not told its circle is wrong."""
    frames = []
    for _ in range(SURROUND_FRAMES):
        image = np.zeros((240, 320, 3), np.uint8)
        cv2.ellipse(image, (150, 100), (60, 28), 20, 0, 360, (230, 230, 230), -1)
        frames.append(image)
    said = judged(frames, FisheyeConfig())
    assert said.words is None
    assert look(frames[0], FisheyeConfig()).circles[0] is not None  # measured, but not taken for the lens
    # a large oval lamp, and a ring of light: neither dark just outside all round nor lit well inside, as a lens is
    for shape in ({"axes": (150, 80), "thickness": -1}, {"axes": (100, 100), "thickness": 6}):
        lamp = [cv2.ellipse(np.zeros((240, 320, 3), np.uint8), (160, 120), shape["axes"], 0, 0, 360, (230, 230, 230),
                            shape["thickness"])] * SURROUND_FRAMES
        assert look(lamp[0], FisheyeConfig(radius_px=240.0)).edges == (False,), shape
        assert not judged(lamp, FisheyeConfig(radius_px=240.0)).fault, shape
    # a round skylight (found by a review): a circle all round, but a small part of the picture, as no lens's is
    skylight = [cv2.circle(np.zeros((240, 320, 3), np.uint8), (170, 110), 45, (230, 230, 230), -1)] * SURROUND_FRAMES
    assert look(skylight[0], FisheyeConfig()).circles[0] is not None and judged(skylight, FisheyeConfig()).words is None


def test_a_night_path_between_dark_walls_under_a_black_sky_draws_no_fault():
    """Found by a review: the scene's own darkness at the top and the sides of the lens made the lit part a
    smaller "lens edge" than the configured circle, a fault for the whole walk. The configured circle's rim,
    where the frame shows it lit inside and dark outside, says the configured circle is the lens's."""
    frames = lens_frames(240, 320, 119.5)
    yy, xx = np.mgrid[:240, :320]
    dark = cv2.GaussianBlur(((yy < 0.8 * 119.5) | (np.abs(xx - 159.5) > 0.5 * 119.5)).astype(np.float32), (0, 0), 5)
    for image in frames:  # black above and beside a lit path ahead, its dark edges soft as a real night's
        image[:] = (image * (1 - dark[..., None]) + 4 * dark[..., None]).astype(np.uint8)
    looks = [look(f, FisheyeConfig()) for f in frames]
    assert sum(one.edges == (True,) for one in looks) >= 3  # the lit part looks like a smaller lens's edge
    assert all(one.configured_edges == (True,) for one in looks)  # but the configured circle's lit rim is the lens's
    assert not judged(frames, FisheyeConfig(), PITCHED).fault


def test_a_circle_still_changing_over_the_first_frames_draws_no_fault():
    """An exposure still settling grows the bright region frame by frame: no steady lens edge to set against the config."""
    frames = [lens_frames(240, 320, radius, seed=i)[0] for i, radius in enumerate((85, 95, 105, 112, 119.5))]
    assert all(look(f, FisheyeConfig(radius_px=240.0)).edges == (True,) for f in frames)
    assert not judged(frames, FisheyeConfig(radius_px=240.0)).fault
    assert judged([frames[-1]] * SURROUND_FRAMES, FisheyeConfig(radius_px=240.0)).fault  # steady: the config is wrong
