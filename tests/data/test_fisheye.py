"""Fisheye preprocessing on synthetic frames: circle finding, masking, lens choice, rotation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from walkaid.config import FisheyeConfig
from walkaid.data.fisheye import Preprocessor, View, find_fisheye_circle, uint8_to_input
from walkaid.errors import UserError


def _disc_frame(h, w, cx, cy, r, seed=0, vignette=False):
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 6, size=(h, w, 3)).astype(np.uint8)  # dark, noisy surround
    inside = np.zeros((h, w), np.uint8)
    cv2.circle(inside, (int(round(cx)), int(round(cy))), int(round(r)), 1, -1)
    texture = rng.integers(60, 250, size=(h, w, 3)).astype(np.uint8)
    if vignette:  # a dark sector at the rim, as real lenses have
        yy, xx = np.mgrid[:h, :w]
        angle = np.arctan2(yy - cy, xx - cx)
        rim = np.hypot(yy - cy, xx - cx) > 0.8 * r
        texture[rim & (angle > 2.0)] = 8
    frame[inside > 0] = texture[inside > 0]
    return frame


@pytest.mark.parametrize("cx,cy,r,vignette", [(200, 150, 120, False), (170.0, 160.0, 140.0, True), (90, 100, 60, False)])
def test_circle_finder_finds_a_drawn_circle(cx, cy, r, vignette):
    frame = _disc_frame(300, 400, cx, cy, r, vignette=vignette)
    fx, fy, fr = find_fisheye_circle(frame)
    assert abs(fx - cx) < 3 and abs(fy - cy) < 3 and abs(fr - r) < 3, (fx, fy, fr)


def test_circle_finder_clipped_by_frame():
    frame = _disc_frame(200, 300, 150, 100, 115)  # the circle runs off top and bottom
    fx, fy, fr = find_fisheye_circle(frame)
    assert abs(fx - 150) < 3 and abs(fy - 100) < 3 and abs(fr - 115) < 3


def test_circle_finder_finds_a_circle_clipped_to_the_corners():
    """Found by a review: a circle clipped on all four sides (only the corners dark) was refused as no fisheye
    picture: its corner arcs bend less than a pixel, and left the convex hull no vertex off the border."""
    frame = _disc_frame(480, 640, 319.5, 239.5, 380)
    fx, fy, fr = find_fisheye_circle(frame)
    assert abs(fx - 319.5) < 2 and abs(fy - 239.5) < 2 and abs(fr - 380) < 2, (fx, fy, fr)
    # a photo whose corners are dark but straight-edged (no arcs of one circle) is still refused (found by a review:
    # such corners were fitted and printed as a lens; so were real rectilinear photos)
    frame = np.random.default_rng(0).integers(60, 250, (480, 640, 3)).astype(np.uint8)
    for corner in ([(0, 0), (80, 0), (0, 60)], [(639, 0), (559, 0), (639, 60)], [(0, 479), (80, 479), (0, 419)],
                   [(639, 479), (559, 479), (639, 419)]):
        cv2.fillPoly(frame, [np.array(corner, np.int32)], (3, 3, 3))
    with pytest.raises(UserError, match="no fisheye circle edge inside the image"):
        find_fisheye_circle(frame)


def test_circle_finder_refuses_a_picture_with_no_circle_edge():
    """Found by an audit: a rectilinear photo (bright to its border) got the frame's enclosing circle, printed
    ready to paste into the config as the lens."""
    frame = _disc_frame(200, 300, 150, 100, 1000)  # a "circle" far larger than the frame: bright all round
    with pytest.raises(UserError, match="no fisheye circle edge inside the image: too little of it shows, the bright region reaching the border"):
        find_fisheye_circle(frame)


def test_circle_finder_refuses_a_dark_image():
    with pytest.raises(UserError):
        find_fisheye_circle(np.zeros((64, 64, 3), np.uint8))


def test_mask_blacks_outside_and_keeps_inside():
    frame = np.full((100, 100, 3), 200, np.uint8)
    pre = Preprocessor(FisheyeConfig(), (100, 100), size=64)
    out = pre.to_uint8(frame)
    assert out.shape == (64, 64, 3) and out.dtype == np.uint8
    yy, xx = np.mgrid[:64, :64]
    rr = np.hypot(yy + 0.5 - 32, xx + 0.5 - 32)
    assert (out[rr > 33] == 0).all()
    assert (out[rr < 30] == 200).all()
    unmasked = Preprocessor(FisheyeConfig(mask_outside=False), (100, 100), size=64).to_uint8(frame)
    assert (unmasked == 200).all()


def test_crop_follows_the_configured_circle_and_colour_order():
    frame = np.zeros((120, 200, 3), np.uint8)
    cv2.circle(frame, (140, 50), 30, (255, 0, 0), -1)  # a blue (BGR) disc off-centre
    cfg = FisheyeConfig(center_x_px=140, center_y_px=50, radius_px=30)
    out = Preprocessor(cfg, (120, 200), size=32).to_uint8(frame)
    centre = out[8:24, 8:24]
    assert (centre[..., 2] > 250).all() and (centre[..., :2] == 0).all()  # RGB: blue is the last channel


@pytest.mark.parametrize("lens,value", [("dual-left", 50), ("dual-right", 220)])
def test_dual_lens_picks_its_half(lens, value):
    frame = np.zeros((80, 160, 3), np.uint8)
    frame[:, :80] = 50
    frame[:, 80:] = 220
    out = Preprocessor(FisheyeConfig(lens=lens), (80, 160), size=32).to_uint8(frame)
    yy, xx = np.mgrid[:32, :32]
    inside = np.hypot(yy + 0.5 - 16, xx + 0.5 - 16) < 15
    assert (out[inside] == value).all()


def test_stereo_gives_left_then_right_channels():
    frame = np.zeros((64, 128, 3), np.uint8)
    frame[:, :64] = (10, 20, 30)
    frame[:, 64:] = (110, 120, 130)
    pre = Preprocessor(FisheyeConfig(), (64, 128), size=16, layout="stereo-sbs")
    out = pre.to_uint8(frame)
    assert pre.channels == 6 and out.shape == (16, 16, 6)
    assert out[8, 8].tolist() == [30, 20, 10, 130, 120, 110]
    x = pre.to_stereo_input(frame)
    assert x.shape == (6, 16, 16) and x.dtype == np.float32


def test_rotation_is_counter_clockwise():
    frame = np.zeros((101, 101, 3), np.uint8)
    cv2.circle(frame, (85, 50), 6, (255, 255, 255), -1)  # a marker to the right of centre
    out = Preprocessor(FisheyeConfig(rotation_deg=90), (101, 101), size=101).to_uint8(frame)
    ys, xs = np.nonzero(out[..., 0] > 128)
    assert abs(xs.mean() - 50) < 2 and abs(ys.mean() - 15) < 2  # turned to the top
    out = Preprocessor(FisheyeConfig(rotation_deg=-90), (101, 101), size=101).to_uint8(frame)
    ys, xs = np.nonzero(out[..., 0] > 128)
    assert abs(ys.mean() - 85) < 2  # clockwise: to the bottom


def test_tensor_input_range_and_shape():
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, size=(90, 120, 3), dtype=np.uint8)
    pre = Preprocessor(FisheyeConfig(), (90, 120), size=24)
    x = pre.to_tensor_input(frame)
    assert x.shape == (3, 24, 24) and x.dtype == np.float32
    assert x.min() >= -1 and x.max() <= 1
    np.testing.assert_allclose(x, uint8_to_input(pre.to_uint8(frame)))
    assert x[:, 0, 0].tolist() == [-1, -1, -1]  # masked corner is black


def test_wrong_frame_shape_is_refused():
    pre = Preprocessor(FisheyeConfig(), (90, 120), size=24)
    with pytest.raises(UserError, match="camera resolution"):
        pre.to_uint8(np.zeros((91, 120, 3), np.uint8))


# --------------------------------------------------------------------------- the view of the walking area


def _line_frame(size: int, degrees_below: float) -> np.ndarray:
    """A 180-degree equidistant lens image, black but for a bright row ``degrees_below`` the axis."""
    frame = np.zeros((size, size, 3), np.uint8)
    row = int(round((size - 1) / 2 + size / 2 * degrees_below / 90))
    frame[row - 1: row + 2] = 255
    return frame


def test_the_whole_view_is_the_plain_crop():
    frame = _disc_frame(200, 200, 99.5, 99.5, 100, seed=3)
    plain = Preprocessor(FisheyeConfig(), (200, 200), 48).to_uint8(frame)
    assert np.array_equal(plain, Preprocessor(FisheyeConfig(), (200, 200), 48, view=View()).to_uint8(frame))


def test_a_pitched_view_centres_what_lies_that_far_below_the_axis():
    frame = _line_frame(256, 20.0)
    out = Preprocessor(FisheyeConfig(), (256, 256), 64, view=View(fov_deg=70.0, pitch_deg=20.0)).to_uint8(frame)[..., 0]
    bright_rows = np.flatnonzero(out[:, 32] > 100)
    assert bright_rows.min() >= 30 and bright_rows.max() <= 33
    whole = Preprocessor(FisheyeConfig(), (256, 256), 64).to_uint8(frame)[..., 0]
    assert np.flatnonzero(whole[:, 32] > 100).min() > 36  # the whole view has it well below the centre


def test_a_narrow_view_magnifies():
    frame = _line_frame(256, 10.0)
    narrow = Preprocessor(FisheyeConfig(), (256, 256), 64, view=View(fov_deg=60.0)).to_uint8(frame)[..., 0]
    whole = Preprocessor(FisheyeConfig(), (256, 256), 64).to_uint8(frame)[..., 0]
    # 10 degrees below the axis: 10/30 of the way to the narrow view's rim, 10/90 of the whole view's.
    assert abs(np.flatnonzero(narrow[:, 32] > 100).mean() - 31.5 - 32 * 10 / 30) <= 1.5
    assert abs(np.flatnonzero(whole[:, 32] > 100).mean() - 31.5 - 32 * 10 / 90) <= 1.5


@pytest.mark.parametrize("fov, pitch", [(5.0, 0.0), (200.0, 0.0), (90.0, 85.0), (90.0, -70.0)])
def test_a_view_out_of_range_is_refused(fov, pitch):
    with pytest.raises(UserError, match="view"):
        View(fov, pitch)


def test_a_walks_recorded_circle_wins_over_the_config_and_a_mono_walk_is_one_lens():
    from walkaid.data.fisheye import fisheye_for_camera
    from walkaid.data.walk import CameraModel

    config = FisheyeConfig(lens="dual-left", center_x_px=10.0, radius_px=20.0, rotation_deg=90.0)
    mono = fisheye_for_camera(CameraModel(cx_px=50, cy_px=40, radius_px=None), "mono", config)
    assert (mono.lens, mono.center_x_px, mono.center_y_px, mono.radius_px) == ("single", 50.0, 40.0, 20.0)
    assert mono.rotation_deg == 90.0 and config.center_x_px == 10.0  # the config's own settings stay as they were
    stereo = fisheye_for_camera(CameraModel(), "stereo-sbs", config)
    assert stereo == config  # nothing recorded: the config decides, its lens included
    assert fisheye_for_camera(CameraModel(), "mono") == FisheyeConfig()


@pytest.mark.parametrize("lens, layout", [("single", "mono"), ("dual-right", "stereo-sbs")])
def test_a_recording_replays_with_the_circle_it_was_recorded_through(lens, layout):
    from walkaid.data.fisheye import camera_for_fisheye, fisheye_for_camera
    from walkaid.data.walk import CameraModel

    live = FisheyeConfig(lens=lens, center_x_px=30.0, center_y_px=31.0, radius_px=29.0)
    circle, recorded_layout = camera_for_fisheye(live)
    assert recorded_layout == layout
    replayed = fisheye_for_camera(CameraModel(**circle), recorded_layout, FisheyeConfig(lens=lens))
    assert (replayed.center_x_px, replayed.center_y_px, replayed.radius_px) == (30.0, 31.0, 29.0)
    assert replayed.lens == lens



@pytest.mark.parametrize("lens, model_layout, frame_shape, circle, layout", [
    ("single", "mono", (240, 320), (159.5, 119.5, 120.0), "mono"),
    ("dual-right", "mono", (240, 640), (159.5, 119.5, 120.0), "stereo-sbs"),
    ("single", "stereo-sbs", (240, 640), (159.5, 119.5, 120.0), "stereo-sbs"),  # a stereo model reads both halves
])
def test_a_recording_through_the_default_circle_records_that_circle(lens, model_layout, frame_shape, circle, layout):
    """Found by a walk-through: a walk recorded under the defaults said its circle was unknown, so a config
    replaying it with another fisheye.radius_px read its frames through that one, against the rule that
    the walk's own camera wins. (And by a review: a stereo model's recording was recorded as one mono lens.)"""
    from walkaid.data.fisheye import camera_for_fisheye, fisheye_for_camera, lens_circle, lens_rect
    from walkaid.data.walk import CameraModel

    live = FisheyeConfig(lens=lens)
    recorded, recorded_layout = camera_for_fisheye(live, frame_shape, model_layout)
    assert (recorded["cx_px"], recorded["cy_px"], recorded["radius_px"]) == circle and recorded_layout == layout
    read = lens if lens != "single" or layout == "mono" else "dual-left"
    replayed = fisheye_for_camera(CameraModel(**recorded), layout, FisheyeConfig(lens=lens, radius_px=100.0))
    assert lens_circle(replayed, *lens_rect(read, frame_shape)[2:]) == lens_circle(live, *lens_rect(read, frame_shape)[2:])


def test_a_config_that_reads_the_lens_otherwise_than_the_model_was_trained_is_refused():
    from walkaid.config import FisheyeConfig
    from walkaid.data.fisheye import check_model_preprocessing
    from walkaid.errors import UserError

    trained = {"normalisation": "rgb/127.5-1", "color": "RGB", "fisheye": {"lens": "single", "mask_outside": True}}
    check_model_preprocessing(trained, FisheyeConfig(), "m.pt")  # the same: fine
    check_model_preprocessing(trained, FisheyeConfig(lens="dual-left", rotation_deg=10), "m.pt")  # another camera: fine
    check_model_preprocessing(None, FisheyeConfig(), "old.pt")  # a file from before the record
    with pytest.raises(UserError, match=r"m.pt was trained on frames with mask_outside: true, but the config's fisheye.mask_outside is false"):
        check_model_preprocessing(trained, FisheyeConfig(mask_outside=False), "m.pt")
    with pytest.raises(UserError, match="m.pt expects BGR input"):
        check_model_preprocessing({**trained, "color": "BGR"}, FisheyeConfig(), "m.pt")


def test_find_circle_says_a_missing_file_or_a_folder_is_one(tmp_path, capsys):
    from walkaid.cli import main

    (tmp_path / "junk.png").write_text("not an image")
    for arg, line in ((tmp_path / "missing.png", "no such image file"),  # was "not a readable image", as for junk
                      (tmp_path, "a folder; name one frame of the lens, e.g. a .png or .jpg"),
                      (tmp_path / "junk.png", "cannot read the image (damaged or not an image)")):
        assert main(["dataset", "find-circle", str(arg)]) == 2
        assert capsys.readouterr().err.strip().splitlines() == [f"walkaid: error: {arg}: {line}"]
    import cv2
    import numpy as np

    ok, coded = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8))
    (tmp_path / "cut.jpg").write_bytes(coded.tobytes()[: coded.size * 8 // 10])  # as every reader of images says it
    assert main(["dataset", "find-circle", str(tmp_path / "cut.jpg")]) == 2
    assert "cut.jpg: a JPEG cut short" in capsys.readouterr().err


def test_a_frame_of_another_channel_count_or_bit_depth_is_named_for_what_it_is():
    """Found by an audit: a grey or BGRA frame was called a changed resolution, and a 16-bit frame went
    through to the network with inputs up to 427 instead of [-1, 1]."""
    pre = Preprocessor(FisheyeConfig(), (48, 64), 32)
    for frame, message in ((np.zeros((48, 64), np.uint8), r"frame has 1 channel \(grey\); the model reads colour frames of 3"),
                           (np.zeros((48, 64, 4), np.uint8), "frame has 4 channels; the model reads colour frames of 3"),
                           (np.zeros((48, 64, 3), np.uint16), "frame is uint16; the model reads 8-bit frames"),
                           (np.zeros((40, 64, 3), np.uint8), r"the preprocessor was built for 48x64x3 \(camera resolution")):
        with pytest.raises(UserError, match=message):
            pre.to_uint8(frame)
    assert pre.to_uint8(np.zeros((48, 64, 3), np.uint8)).shape == (32, 32, 3)


def test_find_circle_asks_whether_a_two_to_one_frame_is_a_dual_fisheye(tmp_path, capsys):
    """Found by a caregiver's walk-through: a THETA frame measured as one lens printed lens: single, no hint."""
    from walkaid.cli import main

    frame = np.concatenate([_disc_frame(150, 150, 74.5, 74.5, 70), _disc_frame(150, 150, 74.5, 74.5, 70, seed=1)], axis=1)
    cv2.imwrite(str(tmp_path / "pair.png"), frame)
    assert main(["dataset", "find-circle", str(tmp_path / "pair.png")]) == 0
    assert "two fisheyes side by side? --lens dual-left" in capsys.readouterr().out
    assert main(["dataset", "find-circle", str(tmp_path / "pair.png"), "--lens", "dual-left"]) == 0
    assert "side by side" not in capsys.readouterr().out
