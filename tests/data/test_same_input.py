"""Training and live use see the same pixels: a frame through `dataset build` (at the model's size)
and through the live loop's preprocessing agree to within one grey level."""

from __future__ import annotations

import numpy as np
import torch

from walkaid.config import WalkaidConfig
from walkaid.data.build import BuildOptions, build_dataset
from walkaid.data.dataset import load_dataset
from walkaid.data.sim.simulate import SimSettings, simulate_walk
from walkaid.data.walk import open_walk
from walkaid.replay.inputs import open_input
from walkaid.replay.replay import walk_config
from walkaid.runtime.audio import NullSink
from walkaid.runtime.loop import build_loop_parts
from walkaid.runtime.model import load_model
from walkaid.train.data import load_images, to_float


def test_a_frame_through_the_training_path_and_the_live_path(tmp_path, tiny_model):
    model = load_model(tiny_model)
    walk_dir = simulate_walk(tmp_path / "walk", seed=4, settings=SimSettings(seconds=9.0, size_px=96))
    build_dataset([walk_dir], tmp_path / "ds", BuildOptions(size=model.input_size, hand_per_class=1, progress=False,
                                                            split_by="time", horizon_m=1.0))
    train = load_dataset(tmp_path / "ds").splits["train"]
    trained_on = to_float(load_images(train, np.array([0]), model.input_size))[0]  # (3, S, S)

    config = walk_config(WalkaidConfig(), open_input(walk_dir))
    live = build_loop_parts(config, model=model, sink=NullSink())["preprocess"]
    first = next(open_walk(walk_dir).frames())
    seen_live = torch.as_tensor(np.asarray(live(first.image_bgr)))[0]
    assert seen_live.shape == trained_on.shape
    assert float((seen_live - trained_on).abs().max()) <= 1.0 / 127.5 + 1e-6


def test_with_a_view_of_the_walking_area_too_and_the_model_file_carries_it(tmp_path, tiny_model):
    from types import SimpleNamespace

    from walkaid.export.script import checkpoint_metadata
    from walkaid.runtime.model import ModelInfo

    walk_dir = simulate_walk(tmp_path / "walk", seed=4, settings=SimSettings(seconds=9.0, size_px=96))
    view = {"fov_deg": 70.0, "pitch_deg": 20.0}
    meta = build_dataset([walk_dir], tmp_path / "ds", BuildOptions(size=32, hand_per_class=1, progress=False, split_by="time",
                                                                   horizon_m=1.0, view_fov_deg=70.0, view_pitch_deg=20.0))
    assert meta["view"] == view
    # export writes the calibration dataset's view into the model file's metadata ...
    written = checkpoint_metadata({}, SimpleNamespace(dataset_meta=meta, fingerprint=meta["fingerprint"]))
    assert written["preprocessing"]["view"] == view
    # ... and the live loop preprocesses with the model's view.
    model = load_model(tiny_model)
    model.info = ModelInfo(input_size=32, channels=3, metadata={"preprocessing": {"view": view}})
    train = load_dataset(tmp_path / "ds").splits["train"]
    trained_on = to_float(load_images(train, np.array([0]), 32))[0]
    live = build_loop_parts(walk_config(WalkaidConfig(), open_input(walk_dir)), model=model, sink=NullSink())["preprocess"]
    seen_live = torch.as_tensor(np.asarray(live(next(open_walk(walk_dir).frames()).image_bgr)))[0]
    assert float((seen_live - trained_on).abs().max()) <= 1.0 / 127.5 + 1e-6
    whole = build_loop_parts(walk_config(WalkaidConfig(), open_input(walk_dir)), model=load_model(tiny_model),
                             sink=NullSink())["preprocess"]
    assert float((torch.as_tensor(np.asarray(whole(next(open_walk(walk_dir).frames()).image_bgr)))[0] - trained_on).abs().max()) > 0.1


def test_one_normalisation_bit_for_bit_everywhere():
    """Found by a helper: training, export and adapt divided by 127.5 and the live path multiplied by 2/255;
    111 of the 256 grey levels differed by one float32 step, so the export check never ran the live rule."""
    from walkaid.data.fisheye import uint8_tensor_to_input, uint8_to_input
    from walkaid.export.frames import to_tensor

    levels = np.arange(256, dtype=np.uint8).reshape(1, 16, 16, 1).repeat(3, axis=-1)  # every grey level
    live = uint8_to_input(levels)
    assert np.array_equal(to_float(torch.from_numpy(levels).permute(0, 3, 1, 2).contiguous()).numpy(), live)
    assert np.array_equal(uint8_tensor_to_input(torch.from_numpy(levels).permute(0, 3, 1, 2).contiguous()).numpy(), live)
    assert np.array_equal(to_tensor(levels, 16).numpy(), live)


def test_a_stereo_pair_is_resized_per_camera_for_export_as_for_training():
    """Found by a helper: export resized all six channels in one OpenCV call, which takes at most four:
    `walkaid export --calibration` on a 96 px stereo dataset for a 64 px model was a traceback."""
    from types import SimpleNamespace

    from walkaid.export.frames import to_tensor

    rng = np.random.default_rng(0)
    pairs = rng.integers(0, 256, (2, 96, 96, 6), dtype=np.uint8)
    trained_on = to_float(load_images(SimpleNamespace(images=pairs), np.arange(2), 64))  # a split's images
    assert np.array_equal(to_tensor(pairs, 64).numpy(), trained_on.numpy())
