"""Training-time augmentation: what changes between buildings, cameras and frames, not what is ahead.

A hazard is a hazard whichever way the corridor turns, however bright the lights, however
sharp the lens and however noisy the sensor; the model should answer the same. Each image of a
batch gets, independently and with the settings of ``AugmentSettings``:

- a left-right mirror (the wearer's left becomes the right: stereo pairs swap eyes);
- an exposure change, a gain of 2**u stops, u uniform in [-exposure_stops, exposure_stops];
- a colour cast (the building's palette and its lights' white balance), a gain of 2**v per
  colour channel, each v uniform in [-colour_stops, colour_stops];
- a Gaussian blur of sigma uniform in [0, blur_sigma_px] (focus, motion);
- Gaussian sensor noise of sigma uniform in [0, noise_grey_levels] grey levels;
- a JPEG round trip at a quality uniform in [jpeg_quality_min, 95], with probability jpeg_p.

Only the lens circle changes: pixels that were black (outside the fisheye mask) stay black, as
the live preprocessing leaves them. Images are uint8 (B, C, S, S) in and out, so the rest of
training (``to_float``) sees exactly the kind of input the live loop gives it.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from walkaid.data.flip import flip_horizontal


def step_rng(seed: int, step: int, salt: int) -> np.random.Generator:
    """The augmentation draws of one training step: a function of (seed, step), so a resumed run repeats them."""
    return np.random.default_rng([seed, step, salt])


def augment(images: torch.Tensor, rng: np.random.Generator, settings, stereo: bool = False) -> torch.Tensor:
    """uint8 (B, C, S, S) -> augmented uint8 (B, C, S, S); ``settings`` is an ``AugmentSettings``."""
    if not settings.enabled or not len(images):
        return images
    x = images.permute(0, 2, 3, 1).numpy()  # (B, S, S, C) uint8
    out = np.stack([augment_image(img, rng, settings, stereo, *draw_view(rng, settings)) for img in x])
    return torch.from_numpy(out).permute(0, 3, 1, 2).contiguous()


def augment_walk(images: torch.Tensor, walk: np.ndarray, frame: np.ndarray, copy: int, seed: int, settings,
                 stereo: bool = False) -> torch.Tensor:
    """An augmented copy of frames of recorded walks, as a camera would have seen the same walk.

    Mirror, exposure and colour cast are drawn once per (walk, copy): the whole walk turns the
    other way or is brighter or another colour, as the LSTM would meet it. Blur, noise and JPEG
    are drawn per frame.
    """
    if not settings.enabled or not len(images):
        return images
    x = images.permute(0, 2, 3, 1).numpy()
    out = np.stack([augment_image(img, np.random.default_rng([seed, copy, int(w), int(f)]), settings, stereo,
                                  *draw_view(np.random.default_rng([seed, copy, int(w)]), settings))
                    for img, w, f in zip(x, walk, frame)])
    return torch.from_numpy(out).permute(0, 3, 1, 2).contiguous()


def draw_view(rng: np.random.Generator, s) -> tuple[bool, float, np.ndarray]:
    """(mirror?, exposure gain, colour cast (3,): a gain per colour channel) for one image or one walk.

    The colour cast is drawn only when ``colour_stops`` > 0, so the draws of runs without it are unchanged.
    """
    mirror = bool(s.flip and rng.random() < 0.5)
    gain = float(2.0 ** rng.uniform(-s.exposure_stops, s.exposure_stops)) if s.exposure_stops > 0 else 1.0
    cast = 2.0 ** rng.uniform(-s.colour_stops, s.colour_stops, 3) if s.colour_stops > 0 else np.ones(3)
    return mirror, gain, cast


def augment_image(img: np.ndarray, rng: np.random.Generator, s, stereo: bool, mirror: bool, gain: float,
                  cast: np.ndarray) -> np.ndarray:
    """One uint8 (S, S, C) image: mirrored if asked, ``gain`` applied, ``cast`` to each camera's three
    colour channels (not to a depth channel), then blur, noise and JPEG drawn from ``rng``."""
    lens = img.max(axis=-1, keepdims=True) > 0  # inside the fisheye circle
    if mirror:
        img = flip_horizontal(img, stereo=stereo)
        lens = lens[:, ::-1]
    channels = img.shape[-1]
    gains = np.full(channels, gain)
    gains[: channels // 3 * 3] *= np.tile(cast, channels // 3)
    x = img.astype(np.float32) * gains.astype(np.float32)
    if s.blur_sigma_px > 0:
        sigma = rng.uniform(0, s.blur_sigma_px)
        if sigma > 0.2:
            x = _per_camera(x, lambda c: cv2.GaussianBlur(c, (0, 0), sigma))
    if s.noise_grey_levels > 0:
        x += rng.normal(0, rng.uniform(0, s.noise_grey_levels), x.shape).astype(np.float32)
    out = np.clip(np.rint(x), 0, 255).astype(np.uint8)
    if s.jpeg_p > 0 and rng.random() < s.jpeg_p:
        quality = int(rng.integers(s.jpeg_quality_min, 96))
        out = _per_camera(out, lambda c: _jpeg(c, quality))
    return np.where(lens, out, 0).astype(np.uint8)


def _per_camera(img: np.ndarray, fn) -> np.ndarray:
    """Apply ``fn`` to each 3-channel camera of an (S, S, C) image (cv2 takes at most 4 channels)."""
    if img.shape[-1] <= 4:
        return fn(np.ascontiguousarray(img)).reshape(img.shape)
    return np.concatenate([fn(np.ascontiguousarray(img[..., c : c + 3])).reshape(*img.shape[:2], -1)
                           for c in range(0, img.shape[-1], 3)], axis=-1)


def _jpeg(img: np.ndarray, quality: int) -> np.ndarray:
    if img.shape[-1] not in (1, 3):
        return img
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED).reshape(img.shape) if ok else img
