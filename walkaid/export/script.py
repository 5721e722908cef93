"""``walkaid export``: checkpoint -> StepModel -> (int8) -> TorchScript -> verified file.

The file is written under a temporary name beside ``--out``, reloaded through the same loader
the runtime uses, verified against the float nets, and only then renamed into place: a model
that fails verification leaves nothing at ``--out`` (and an existing file there untouched).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn

from walkaid import __version__
from walkaid.data.fisheye import NORMALISATION, STEREO_CHANNELS
from walkaid.errors import UserError
from walkaid.outdir import atomic_file, require_free_space
from walkaid.export.frames import FrameSet, dataset_frames, generated_frames
from walkaid.export.graph import StepModel, build_step_model
from walkaid.modelfile import FORMAT, META_NAME, how_to_export, load_exported
from walkaid.export.quantize import DEFAULT_ENGINE, activation_bits, quantize_step_model, quiet_quantization_warnings
from walkaid.export.verify import MAX_ABS_DP, MAX_FLIP_FRACTION, candidate_outputs, compare, reference_outputs, require

log = logging.getLogger(__name__)

CHECKPOINT_NAME = "gonet-t.ckpt"  # what a run directory holds
SAVE_MARGIN_BYTES = 4_000_000  # TorchScript code, metadata and the zip archive beside the weights


def weights_sha256(nets: dict[str, nn.Module]) -> str:
    """sha256 over the float state dicts: net name, tensor name, dtype, shape and bytes, in sorted order."""
    digest = hashlib.sha256()
    for name in sorted(nets):
        for key, tensor in sorted(nets[name].state_dict().items()):
            t = tensor.detach().cpu().contiguous()
            digest.update(f"{name}.{key}:{t.dtype}:{tuple(t.shape)}".encode())
            digest.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else t.view(torch.int16).numpy().tobytes())
    return digest.hexdigest()


def weights_bytes(nets: dict[str, nn.Module]) -> int:
    """The bytes of the nets' float weights and buffers: about what one saved copy of them takes."""
    return sum(t.numel() * t.element_size() for net in nets.values() for t in net.state_dict().values())


def export_model(
    nets: dict[str, nn.Module],
    out: str | Path,
    frames: FrameSet,
    *,
    precision: str = "int8",
    engine: str = DEFAULT_ENGINE,
    meta: dict[str, Any] | None = None,
    max_abs_dp: float = MAX_ABS_DP,
    max_flip_fraction: float = MAX_FLIP_FRACTION,
    quantizer: Callable[..., StepModel] = quantize_step_model,
) -> dict[str, Any]:
    """Export GONet+T nets to a verified TorchScript file at ``out``; returns the metadata written.

    ``meta`` adds to (and may override) the metadata derived from the nets: preprocessing,
    thresholds, data_fingerprint... ``quantizer`` is replaceable for tests.
    """
    if precision not in ("int8", "fp32"):
        raise ValueError(f"precision must be int8 or fp32, got {precision!r}")
    out = Path(out)
    if out.is_dir():
        raise UserError(f"{out}: is a directory; --out names the model file, e.g. models/gonet-t.int8.pt")
    nets = {k: v.eval() for k, v in nets.items()}
    # the verified file and the final one lie side by side for a moment; the int8 file is smaller than this
    require_free_space(out.parent, 2 * weights_bytes(nets) + SAVE_MARGIN_BYTES, f"exporting {out.name}")
    out.parent.mkdir(parents=True, exist_ok=True)
    quiet_quantization_warnings()
    cfg = nets["temporal"].cfg
    model = build_step_model(nets)
    bits = None
    if precision == "int8":
        bits = activation_bits(engine)
        model = quantizer(model, frames.calibration, engine, bits)
    scripted = torch.jit.script(model)

    metadata: dict[str, Any] = {
        "format": FORMAT,
        "walkaid_version": __version__,
        "arch": "gonet-t",
        "features": cfg.features,
        "image_size": cfg.image_size,
        "channels": cfg.channels,
        "layout": "stereo" if cfg.channels == STEREO_CHANNELS else "mono",
        "depth": cfg.channels == 4,
        "config": dataclasses.asdict(cfg),
        "preprocessing": {"normalisation": NORMALISATION, "color": "RGB", "fisheye": None},
        "thresholds": None,
        "precision": precision,
        "quantized_engine": engine if precision == "int8" else None,
        "quantization": _scheme(bits) if precision == "int8" else None,
        "calibration": {"frames": len(frames.calibration), "source": frames.source} if precision == "int8" else None,
        "data_fingerprint": frames.fingerprint,
        "weights_sha256": weights_sha256(nets),
        "verification": None,
        **(meta or {}),
    }

    reference = reference_outputs(nets, frames.verification)
    fd, first = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".check", dir=out.parent)
    os.close(fd)
    first = Path(first)
    try:
        # (1) save, reload through the runtime's loader, verify the reloaded file against the float nets
        torch.jit.save(scripted, str(first), _extra_files={META_NAME: json.dumps(metadata)})
        loaded, _ = load_exported(first, cfg.image_size, cfg.channels)
        outputs = candidate_outputs(loaded, frames.verification)
        result = compare(reference, outputs, max_abs_dp, max_flip_fraction)
        log.info("verification (%s): %s", frames.source, result.as_dict())
        require(result, f"the {precision} export of {cfg.image_size} px w={cfg.width}")
        # (2) write the final file with the figures; its outputs must equal the verified file's exactly
        metadata["verification"] = {**result.as_dict(), "source": frames.source}
        with atomic_file(out) as final:
            torch.jit.save(loaded, str(final), _extra_files={META_NAME: json.dumps(metadata, indent=1, sort_keys=True)})
            again, _ = load_exported(final, cfg.image_size, cfg.channels)
            if not torch.equal(candidate_outputs(again, frames.verification[:1])[0], outputs[0][: len(frames.verification[0])]):
                raise RuntimeError("re-saving the verified model changed its outputs")
    finally:
        first.unlink(missing_ok=True)
    return metadata  # its callers say what they wrote


def _scheme(bits: int) -> dict[str, Any]:
    activations = ("uint8 per tensor, full 8-bit range: needs a CPU whose engine computes it exactly (VNNI), checked when loading"
                   if bits == 8 else "uint8 per tensor, the engine-default 7-bit range (safe on CPUs without VNNI)")  # fmt: skip
    return {
        "method": "eager-mode post-training static quantization (torch.ao.quantization), histogram-calibrated, bias-corrected",
        "int8": "InvGen, Gen and Dis convolution stacks (BatchNorm folded; Gen's ConvTranspose2d as sub-pixel Conv2d) "
        "and the latent Linears (to_latent, project)",
        "fp32": "temporal head: reduce Linears, LSTM, output Linear; tanh of I'",
        "weights": "int8 per output channel",
        "activations": activations + "; calibrated on train frames, half positives",
        "activation_bits": bits,
    }


def resolve_checkpoint(source: str | Path) -> Path:
    """RUN directory -> RUN/gonet-t.ckpt; a file stays as it is."""
    source = Path(source)
    if source.is_dir():
        path = source / CHECKPOINT_NAME
        if not path.is_file():
            from walkaid.data.walk import META_FILE as WALK_META_FILE

            if (source / WALK_META_FILE).is_file():
                raise UserError(f"{source}: a recorded walk, not a model: give a model file with its checkpoint beside it "
                                "(models/gonet-t.fp32.pt), a checkpoint (.ckpt) or a training run")
            if (source / "run.json").is_file():
                raise UserError(f"{source}: a training run without {CHECKPOINT_NAME}, which its last stage (GONet+T) writes: "
                                f"finish the run with `walkaid train all --resume {source}`, then export it")
            raise UserError(f"{source}: run directory without {CHECKPOINT_NAME} (GONet+T training writes it)")
        return path
    if not source.exists():
        raise UserError(f"{source}: no such run directory or checkpoint file")
    return source


def load_gonet_t(source: str | Path) -> tuple[dict[str, Any], dict[str, nn.Module]]:
    """A run directory or GONet+T checkpoint -> (its payload, its nets in eval mode); UserError otherwise."""
    from walkaid.checkpoint import GONET_T_NETS, load_checkpoint, load_nets

    path = resolve_checkpoint(source)
    payload = load_checkpoint(path)
    nets = {name: net.eval() for name, net in load_nets(path).items()}
    missing = GONET_T_NETS - set(nets)
    if missing:
        raise UserError(f"{path}: not a GONet+T checkpoint (no {', '.join(sorted(missing))}; it has {', '.join(sorted(nets))}) "
                        f"{how_to_export(path)}")
    return payload, nets


def trained_view(payload: dict[str, Any], frames: FrameSet) -> dict | None:
    """The part of the fisheye the network was trained on (None: the whole lens), as the model file records it.

    The checkpoint says (training records its dataset's view in every checkpoint); a checkpoint
    written before it did takes the calibration dataset's, else the whole lens, with a warning.
    A calibration dataset of another view is refused: its frames are not what the model sees.
    """
    from walkaid.data.fisheye import View

    dataset = frames.dataset_meta
    if "view" not in payload:
        if dataset is None:
            log.warning("the checkpoint does not record the view it was trained on: the model file says the whole lens "
                        "(pass --calibration with its dataset to take the dataset's view)")
        return (dataset or {}).get("view")
    if dataset is not None and View.from_meta(dataset.get("view")) != View.from_meta(payload["view"]):
        raise UserError(f"--calibration: the dataset shows {View.from_meta(dataset.get('view')).describe()}, but the model was "
                        f"trained on {View.from_meta(payload['view']).describe()} (calibrate on the model's own dataset)")
    return payload["view"]


def checkpoint_metadata(payload: dict[str, Any], frames: FrameSet) -> dict[str, Any]:
    """What the metadata takes from the checkpoint and the dataset: fisheye settings, thresholds, fingerprint."""
    from walkaid.config import SENSITIVITY_PRESETS, FisheyeConfig

    train_config = payload.get("train_config") if isinstance(payload.get("train_config"), dict) else {}
    dataset = frames.dataset_meta or {}
    fisheye = train_config.get("fisheye") or dataset.get("fisheye") or (dataset.get("preprocessing") or {}).get("fisheye")
    fisheye_source = "checkpoint" if train_config.get("fisheye") else ("dataset" if fisheye else "default config")
    thresholds = payload.get("thresholds") or train_config.get("thresholds")
    if not thresholds:
        standard = SENSITIVITY_PRESETS["standard"]
        thresholds = {"t_enter": standard["t_enter"], "t_exit": standard["t_exit"], "source": "standard preset"}
    return {
        "preprocessing": {
            "normalisation": NORMALISATION,
            "color": "RGB",
            "fisheye": fisheye or FisheyeConfig().model_dump(),
            "fisheye_source": fisheye_source,
            "view": trained_view(payload, frames),
        },
        "thresholds": thresholds,
        "data_fingerprint": payload.get("data_fingerprint") or frames.fingerprint,
        "checkpoint": {"stage": payload.get("stage"), "walkaid_version": payload.get("walkaid_version"),
                       **{key: payload[key] for key in ("stage_steps", "adapt_steps", "step") if key in payload}},
    }


def export_checkpoint(
    source: str | Path,
    out: str | Path,
    *,
    precision: str = "int8",
    calibration: str | Path | None = None,
    verify_frames: int = 200,
    **kwargs: Any,
) -> dict[str, Any]:
    """``walkaid export``: a run directory or GONet+T checkpoint -> verified model file."""
    payload, nets = load_gonet_t(source)
    cfg = nets["temporal"].cfg
    if calibration is not None:
        frames = dataset_frames(calibration, cfg.image_size, cfg.channels, verification=verify_frames)
    else:
        frames = generated_frames(nets["gen"], verification=verify_frames)
    meta = checkpoint_metadata(payload, frames)
    return export_model(nets, out, frames, precision=precision, meta=meta, **kwargs)
