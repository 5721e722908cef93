"""The model as the live loop sees it: a recurrent step from a frame to p(traversable).

:class:`TraversabilityModel` is the interface the loop uses (fakes in tests implement it);
:func:`load_model` loads the TorchScript file ``walkaid export`` writes, through
``walkaid.modelfile`` (the interface is in docs/architecture.md, "Exported model"). The loop owns the recurrent state:
``state = model.initial_state()`` then ``p, state, energies = model.step(x, state)`` per frame.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from walkaid.errors import UserError

log = logging.getLogger(__name__)

Energies = tuple[float, float, float]


class TraversabilityModel(Protocol):
    """What the loop needs from a model."""

    input_size: int  # S: the network input is (1, C, S, S)
    channels: int  # C: 3 mono RGB, 6 stereo, 4 RGB-D

    def initial_state(self) -> Any:
        """The recurrent state before the first frame (and after a model error)."""

    def step(self, frame_tensor, state: Any) -> tuple[float, Any, Energies]:
        """One frame: float32 (1, C, S, S) in [-1, 1] -> (p traversable 0..1, new state,
        residual energies (left, centre, right) of the lower half of the view)."""


@dataclass(frozen=True)
class ModelInfo:
    """What the loop uses from an exported model's ``walkaid.json`` (all of it is in ``metadata``)."""

    input_size: int
    channels: int
    layout: str = "mono"  # "mono" | "stereo"
    quantization_engine: str | None = None
    thresholds: dict[str, Any] = field(default_factory=dict)  # recommended t_enter, t_exit
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def view(self) -> dict[str, float] | None:
        """The part of the fisheye the model was trained on (``preprocessing.view``; None: the whole lens)."""
        return (self.metadata.get("preprocessing") or {}).get("view")

    @classmethod
    def from_metadata(cls, meta: dict[str, Any]) -> "ModelInfo":
        return cls(
            input_size=int(meta["image_size"]),
            channels=int(meta["channels"]),
            layout=str(meta.get("layout", "mono")),
            quantization_engine=meta.get("quantized_engine"),
            thresholds=dict(meta.get("thresholds") or {}),
            metadata=dict(meta),
        )


class TorchScriptModel:
    """An exported GONet+T: ``step(x, h, c) -> (p, h, c, energies, generated)`` in TorchScript."""

    def __init__(self, module, info: ModelInfo, path: str = "<model>"):
        self.module = module
        self.info = info
        self.path = path
        self.input_size = info.input_size
        self.channels = info.channels
        self.last_generated = None  # I' of the latest step, (1, C, S, S), for replay and the demo

    def initial_state(self):
        import torch

        with torch.inference_mode():
            return tuple(self.module.initial_state())

    def step(self, frame_tensor, state):
        import torch

        with torch.inference_mode():
            p, h, c, energies, generated = self.module.step(frame_tensor, state[0], state[1])
        self.last_generated = generated
        e = energies.reshape(-1).tolist()
        return float(p.reshape(-1)[0]), (h, c), (float(e[0]), float(e[1]), float(e[2]))


def resolve_model_path(path: str | Path) -> Path:
    """``path`` as given, or, for ``models/NAME`` missing from the working folder, the shipped
    model of that name (:func:`walkaid.resources.find_shipped_file`), so ``walkaid run`` works from anywhere."""
    from walkaid.resources import find_shipped_file

    return find_shipped_file(path)


def load_model(path: str | Path, threads: int = 1) -> TorchScriptModel:
    """Load and smoke-test an exported model (``walkaid.modelfile``); any problem is one UserError line."""
    from walkaid.modelfile import load_exported
    from walkaid.threads import use_threads

    path = resolve_model_path(path)
    if path.is_dir():
        raise UserError(f"{path}: a folder, not a model file (of a training run, `walkaid export RUN --fp32 --out FILE` "
                        "makes one)")
    use_threads(threads)
    module, meta = load_exported(path)
    info = ModelInfo.from_metadata(meta)
    if meta.get("untrained"):
        log.warning("%s is an UNTRAINED model: its warnings mean nothing, never walk with it", path)
    log.debug("model %s: %dpx, %d channels, quantization %s", path, info.input_size, info.channels, info.quantization_engine or "none")
    return TorchScriptModel(module, info, str(path))


def check_camera_channels(model) -> None:
    """A model the frames of a camera can feed: 3 channels (one lens) or 6 (a side-by-side pair)."""
    channels = getattr(model, "channels", 3)
    if channels not in (3, 6):
        raise UserError(f"{getattr(model, 'path', 'the model')}: reads {channels} channels; the aid feeds 3 (one lens) "
                        "or 6 (a stereo pair); an RGB-D model is for `walkaid evaluate` only")

