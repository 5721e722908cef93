"""Augmentation: the lens circle changes, the rest stays black; draws are seeded; walks stay one view."""

import numpy as np
import pytest
import torch
from torch import nn

from walkaid.train.augment import augment, augment_walk, step_rng
from walkaid.train.config import AugmentSettings

OFF = {"flip": False, "exposure_stops": 0.0, "blur_sigma_px": 0.0, "noise_grey_levels": 0.0, "jpeg_p": 0.0}


def lens_images(n=4, size=32, seed=0):
    """uint8 (n, 3, S, S): textured discs on black, as the fisheye preprocessing gives them."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:size, :size]
    inside = (yy - size / 2 + 0.5) ** 2 + (xx - size / 2 + 0.5) ** 2 < (size / 2 - 1) ** 2
    img = rng.integers(40, 200, (n, 3, size, size)).astype(np.uint8) * inside
    img[:, :, :, : size // 2] //= 2  # a darker left half, so a mirror shows
    return torch.from_numpy(img.astype(np.uint8)), torch.from_numpy(inside)


def test_outside_the_lens_stays_black_and_inside_changes():
    images, inside = lens_images()
    out = augment(images, step_rng(0, 0, 0), AugmentSettings())
    assert out.dtype == torch.uint8 and out.shape == images.shape
    assert torch.all(out[:, :, ~inside] == 0)
    assert (out[:, :, inside].float() - images[:, :, inside].float()).abs().mean() > 1


def test_the_same_step_draws_the_same_augmentation_and_another_does_not():
    images, _ = lens_images()
    s = AugmentSettings()
    assert torch.equal(augment(images, step_rng(3, 7, 1), s), augment(images, step_rng(3, 7, 1), s))
    assert not torch.equal(augment(images, step_rng(3, 7, 1), s), augment(images, step_rng(3, 8, 1), s))


def test_disabled_or_all_off_returns_the_pixels_unchanged():
    images, _ = lens_images()
    assert torch.equal(augment(images, step_rng(0, 0, 0), AugmentSettings(enabled=False)), images)
    assert torch.equal(augment(images, step_rng(0, 0, 0), AugmentSettings(**OFF)), images)


def test_flip_mirrors_the_image_and_stereo_swaps_the_eyes():
    images, _ = lens_images(n=32)
    out = augment(images, step_rng(0, 0, 0), AugmentSettings(**{**OFF, "flip": True}))
    mirrored = torch.tensor([torch.equal(o, torch.flip(i, dims=(-1,))) for o, i in zip(out, images)])
    same = torch.tensor([torch.equal(o, i) for o, i in zip(out, images)])
    assert mirrored.any() and same.any() and torch.all(mirrored | same)
    stereo = torch.cat([images[:1], images[1:2]], dim=1)  # (1, 6, S, S): left eye, right eye
    for seed in range(8):
        o = augment(stereo, step_rng(seed, 0, 0), AugmentSettings(**{**OFF, "flip": True}), stereo=True)
        if not torch.equal(o, stereo):
            assert torch.equal(o[:, :3], torch.flip(stereo[:, 3:], dims=(-1,)))
            return
    raise AssertionError("no stereo pair was mirrored in 8 draws")


def test_noise_has_about_the_asked_grey_levels():
    images, inside = lens_images(n=64)
    out = augment(images, step_rng(0, 0, 0), AugmentSettings(**{**OFF, "noise_grey_levels": 6.0}))
    sigma = (out.float() - images.float())[:, :, inside].std(dim=(1, 2))  # per image
    # sigma is drawn uniform in [0, 6] per image (rounding to grey levels adds ~0.3)
    assert sigma.max() < 6.5 and sigma.min() < 2 and 2.0 < sigma.mean() < 4.0


def test_a_walk_keeps_one_mirror_and_one_exposure_for_all_its_frames():
    frame, _ = lens_images(n=1)
    images = frame.repeat(6, 1, 1, 1)
    walk, index = np.array([0, 0, 0, 1, 1, 1]), np.arange(6)
    s = AugmentSettings(**{**OFF, "flip": True, "exposure_stops": 1.0})
    outs = [augment_walk(images, walk, index, copy, seed=0, settings=s) for copy in (1, 2, 3)]
    for out in outs:
        assert torch.equal(out[0], out[1]) and torch.equal(out[1], out[2])
        assert torch.equal(out[3], out[4]) and torch.equal(out[4], out[5])
    assert any(not torch.equal(out[0], out[3]) for out in outs)  # walks are drawn apart
    assert torch.equal(augment_walk(images, walk, index, 1, 0, s), outs[0])  # and seeded


def test_batchnorm_statistics_recomputed_on_the_given_images():
    from walkaid.train.gan import recompute_batchnorm_statistics

    torch.manual_seed(0)
    net = nn.Sequential(nn.Conv2d(3, 4, 3), nn.BatchNorm2d(4))
    net[1].running_mean.fill_(5.0)
    net.eval()
    images, _ = lens_images(n=8)
    recompute_batchnorm_statistics(net, images, "cpu", batch_size=8)
    with torch.no_grad():
        conv = net[0](images.float() / 127.5 - 1)
    assert torch.allclose(net[1].running_mean, conv.mean(dim=(0, 2, 3)), atol=1e-5)
    assert not net.training and net[1].momentum == 0.1


def test_a_colour_cast_changes_the_channels_apart_and_leaves_the_rest_alone():
    images, inside = lens_images(n=16)
    out = augment(images, step_rng(0, 0, 0), AugmentSettings(**{**OFF, "colour_stops": 0.5})).float()
    ratio = out[:, :, inside].sum(-1) / images.float()[:, :, inside].sum(-1)  # (n, 3): each channel's gain
    assert torch.all(ratio > 2 ** -0.5 - 0.02) and torch.all(ratio < 2 ** 0.5 + 0.02)
    assert (ratio.max(1).values - ratio.min(1).values).mean() > 0.1  # the channels get different gains


def test_a_depth_channel_gets_the_exposure_but_not_the_colour_cast():
    images, inside = lens_images(n=1)
    rgbd = torch.cat([images, images[:, :1]], dim=1)  # (1, 4, S, S): colour and depth
    cast = augment(rgbd, step_rng(0, 0, 0), AugmentSettings(**{**OFF, "exposure_stops": 0.5, "colour_stops": 0.5}))
    plain = augment(rgbd, step_rng(0, 0, 0), AugmentSettings(**{**OFF, "exposure_stops": 0.5}))  # the same exposure draw
    gain = lambda out, c: float(out[0, c][inside].float().sum() / rgbd[0, c][inside].float().sum())  # noqa: E731
    assert gain(cast, 3) == pytest.approx(gain(plain, 3), abs=0.01)  # depth: exposure only
    assert gain(cast, 0) != pytest.approx(gain(plain, 0), abs=0.02)  # colour: exposure and cast


def test_without_a_colour_cast_the_draws_are_those_of_runs_before_it():
    """A run from before the colour cast resumes with the same augmentation: draw_view uses the generator as it did."""
    from walkaid.train.augment import draw_view

    s = AugmentSettings(exposure_stops=0.5)
    ours, before = step_rng(3, 7, 1), step_rng(3, 7, 1)
    draw_view(ours, s)
    before.random(), before.uniform(-0.5, 0.5)  # mirror, exposure: the draws before the cast existed
    assert ours.random() == before.random()


def test_a_stereo_pair_gets_one_cast_and_a_walk_keeps_it():
    frame, inside = lens_images(n=2)
    stereo = torch.cat([frame[:1], frame[1:2]], dim=1)  # (1, 6, S, S)
    out = augment(stereo, step_rng(0, 0, 0), AugmentSettings(**{**OFF, "colour_stops": 0.5}), stereo=True).float()
    gains = out[0][:, inside].sum(-1) / stereo[0].float()[:, inside].sum(-1)  # (6,)
    assert torch.allclose(gains[:3], gains[3:], atol=0.02) and gains[:3].std() > 0.02
    images, walk = frame[:1].repeat(4, 1, 1, 1), np.array([0, 0, 1, 1])
    walked = augment_walk(images, walk, np.arange(4), 1, seed=0, settings=AugmentSettings(**{**OFF, "colour_stops": 0.5}))
    assert torch.equal(walked[0], walked[1]) and torch.equal(walked[2], walked[3]) and not torch.equal(walked[0], walked[2])
