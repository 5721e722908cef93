"""The dataset as training reads it (docs/architecture.md, "Dataset"), memory-mapped.

``open_dataset`` is the one place training opens a dataset folder (through
``walkaid.data.dataset.load_dataset``). Images stay uint8 until a batch is made, and are
resized (area interpolation) once, when loaded, if the dataset is larger than the model.
"""

from __future__ import annotations

import numpy as np

from walkaid.data.dataset import SPLITS, Dataset, Split, load_dataset
from walkaid.errors import UserError

__all__ = ["SPLITS", "Dataset", "Split", "open_dataset", "check_model_fits", "load_images", "to_float"]


def open_dataset(path) -> Dataset:
    """Read a dataset folder (memory-mapped); any problem is a one-line UserError naming the file."""
    return load_dataset(path)


def check_model_fits(ds: Dataset, image_size: int, channels: int | None = None) -> None:
    """The model can be smaller than the data (resized down) but never larger."""
    if channels is not None and channels != ds.channels:
        raise UserError(f"{ds.path}: images have {ds.channels} channels ({ds.layout}) but the config's model.channels is {channels} (set it to {ds.channels} or null)")
    if ds.image_size < image_size:
        largest = ds.image_size // 16 * 16  # model.image_size: a multiple of 16 from 32
        advice = (f"set model.image_size to {largest} or less" if largest >= 32 else
                  "no model is that small (model.image_size is a multiple of 16 from 32): build the dataset at 32 px or more")
        raise UserError(
            f"{ds.path}: images are {ds.image_size} px but the config's model.image_size is {image_size} px "
            f"({advice}; images are only ever resized down)"
        )


def load_images(split: Split, indices: np.ndarray, size: int):
    """uint8 tensor (n, C, size, size) of the frames ``indices``, resized down if needed."""
    import torch

    from walkaid.data.fisheye import resize_area

    out = np.empty((len(indices), size, size, split.images.shape[-1]), np.uint8)
    for start in range(0, len(indices), 256):
        chunk = np.asarray(split.images[np.sort(indices[start : start + 256])])
        order = np.argsort(np.argsort(indices[start : start + 256]))
        chunk = chunk[order]
        if chunk.shape[1] != size:
            for i, img in enumerate(chunk):
                out[start + i] = resize_area(img, size)
        else:
            out[start : start + len(chunk)] = chunk
    return torch.from_numpy(out).permute(0, 3, 1, 2).contiguous()  # (n, C, S, S)


def to_float(images_uint8):
    """uint8 (B, C, S, S) -> float32 in [-1, 1]: the live path's normalisation (:mod:`walkaid.data.fisheye`)."""
    from walkaid.data.fisheye import uint8_tensor_to_input

    return uint8_tensor_to_input(images_uint8)
