"""The exported model file (``walkaid-model/1``): its format, its metadata, and loading it.

The one module that reads model files: ``walkaid export`` writes them (and verifies its
round trip through :func:`load_exported`), ``walkaid run`` / ``replay`` / ``bench`` load them
through :mod:`walkaid.runtime.model`. It imports nothing of training, and torch only to load
(reading the metadata needs none: `walkaid config check` stays quick).

``load_exported(path, expect_size, expect_channels) -> (module, meta)`` reads the metadata
first (the file is a zip), checks the format and that it fits the config, sets
``torch.backends.quantized.engine`` to the engine the file was quantized for (the engine set
at load time decides which kernels unpack and run the int8 weights), loads the TorchScript
module and runs one step on a blank frame. Every problem is one UserError line naming the file.
"""

from __future__ import annotations

import functools
import json
import math
import warnings
import zipfile
from pathlib import Path
from typing import Any

from walkaid.errors import UserError

FORMAT = "walkaid-model/1"
META_NAME = "walkaid.json"
REQUIRED_INT_KEYS = ("image_size", "channels")


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The ``walkaid.json`` of an exported model, checked for format; UserError on any problem."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path}: a folder, not a model file (give the .pt file `walkaid export` wrote)")
    if path.exists() and not path.is_file():  # a device, a pipe: nothing a model was written to
        raise UserError(f"{path}: not a regular file, so no model file (give the .pt file `walkaid export` wrote)")
    if not path.is_file():
        from walkaid.resources import override_note

        raise UserError(f"{path}: no such model file (make one with `walkaid export`){override_note(path)}")
    try:
        with zipfile.ZipFile(path) as archive:
            names = [n for n in archive.namelist() if n.endswith(f"/extra/{META_NAME}")]
            if not names:
                if any(n.endswith("/data.pkl") for n in archive.namelist()) and not any("/code/" in n for n in archive.namelist()):
                    raise UserError(f"{path}: a training checkpoint, not an exported model file {how_to_export(path)}")
                raise UserError(f"{path}: not a walkaid model (a TorchScript file without {META_NAME} metadata)")
            bad = archive.testzip()  # reads every member and checks its CRC: catches flipped bytes
            if bad is not None:
                raise UserError(f"{path}: corrupted model file (checksum mismatch in {bad}); export it again")
            raw = archive.read(names[0])
    except UserError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
        raise UserError(f"{path}: not a readable model file, truncated or corrupted ({str(exc)[:100] or type(exc).__name__})") from None
    try:
        meta = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        raise UserError(f"{path}: corrupted {META_NAME} metadata (not JSON)") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise UserError(
            f"{path}: model format {found!r} (walkaid {meta.get('walkaid_version', '?') if isinstance(meta, dict) else '?'}); "
            f"this walkaid reads {FORMAT!r}: export the model again with this version"
        )
    for key in REQUIRED_INT_KEYS:
        if not isinstance(meta.get(key), int) or meta[key] < 1:
            raise UserError(f"{path}: {META_NAME} lacks a valid {key!r} (found {meta.get(key)!r}); export the model again")
    problem = _structure_problem(meta)
    if problem:
        raise UserError(f"{path}: {META_NAME} has {problem}; export the model again")
    return meta


def how_to_export(path: Path) -> str:
    """How a model file is made from the training checkpoint ``path``, in brackets: `walkaid export` takes GONet+T's only."""
    from walkaid.checkpoint import GONET_T_NETS, load_checkpoint

    try:
        payload = load_checkpoint(path)
    except UserError:  # damaged: `walkaid export` says how
        payload = None
    if payload is None or GONET_T_NETS <= set(payload.get("nets", {})):
        return "(make one from it with `walkaid export`)"
    run = next((p for p in (path.parent, path.parent.parent) if (p / "run.json").is_file()), None)
    if run is not None and (run / "gonet-t.ckpt").is_file():  # a finished run: export it
        return f"(of the {payload.get('stage')} stage; the run is finished: `walkaid export {run}` exports its gonet-t.ckpt)"
    run = run or "RUN"
    return (f"(of the {payload.get('stage')} stage; `walkaid export` takes the gonet-t.ckpt that `walkaid train all` writes "
            f"last: finish the run with `walkaid train all --resume {run}`, then `walkaid export {run}`)")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _structure_problem(meta: dict[str, Any]) -> str | None:
    """What is malformed in the parts of the metadata the runtime reads (each optional), or None."""
    if meta.get("layout", "mono") not in ("mono", "stereo"):
        return f"an invalid 'layout' {meta['layout']!r} (mono or stereo)"
    thresholds = meta.get("thresholds")
    if thresholds is not None:
        if not isinstance(thresholds, dict):
            return f"an invalid 'thresholds' {thresholds!r} (a mapping)"
        for key in ("t_enter", "t_exit"):
            if key in thresholds and not (_number(thresholds[key]) and 0 <= thresholds[key] <= 1):
                return f"an invalid 'thresholds.{key}' {thresholds[key]!r} (a probability, 0 to 1)"
    preprocessing = meta.get("preprocessing")
    if preprocessing is None:
        return None
    if not isinstance(preprocessing, dict):
        return f"an invalid 'preprocessing' {preprocessing!r} (a mapping)"
    for part in ("fisheye", "view"):
        if preprocessing.get(part) is not None and not isinstance(preprocessing[part], dict):
            return f"an invalid 'preprocessing.{part}' {preprocessing[part]!r} (a mapping)"
    view = preprocessing.get("view") or {}
    for key in ("fov_deg", "pitch_deg"):
        if key in view and not _number(view[key]):
            return f"an invalid 'preprocessing.view.{key}' {view[key]!r} (degrees)"
    from typing import get_args

    from walkaid.config import FisheyeConfig

    lenses = get_args(FisheyeConfig.model_fields["lens"].annotation)  # the config's own choices
    lens = (preprocessing.get("fisheye") or {}).get("lens", "single")
    if lens not in lenses:
        return f"an invalid 'preprocessing.fisheye.lens' {lens!r} ({', '.join(lenses)})"
    return None


def set_engine(engine: str | None, path: str | Path = "<model>") -> None:
    """Select the quantized engine an int8 file needs (no-op for fp32 files)."""
    if engine is None:
        return
    import torch

    supported = torch.backends.quantized.supported_engines
    if engine not in supported:
        raise UserError(f"{path}: needs the quantized engine {engine!r}, which this torch build lacks (it has {', '.join(supported)})")
    torch.backends.quantized.engine = engine


def load_exported(
    path: str | Path, expect_size: int | None = None, expect_channels: int | None = None
) -> tuple[torch.jit.ScriptModule, dict[str, Any]]:
    """Load an exported GONet+T: (TorchScript module with ``initial_state`` and ``step``, metadata).

    ``expect_size`` / ``expect_channels`` are what the config's preprocessing produces; a model
    made for another size or camera layout is refused rather than fed frames it cannot read.
    """
    import torch

    path = Path(path)
    meta = read_metadata(path)
    for key, expected in (("image_size", expect_size), ("channels", expect_channels)):
        if expected is not None and meta.get(key) != expected:
            raise UserError(f"{path}: model {key} is {meta.get(key)!r} but the config needs {expected!r}; export a matching model or fix the config")
    set_engine(meta.get("quantized_engine"), path)
    quantization = meta.get("quantization") if isinstance(meta.get("quantization"), dict) else {}
    if quantization.get("activation_bits") == 8 and not full_range_exact(meta["quantized_engine"]):
        raise UserError(
            f"{path}: int8 model with full-range activations, which this CPU's {meta['quantized_engine']} engine cannot compute "
            "exactly (no VNNI); use the fp32 model (models/gonet-t.fp32.pt) or export int8 on this machine"
        )
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*deprecated.*")
            module = torch.jit.load(str(path), map_location="cpu")
    except Exception as exc:  # a zip that passes CRC but whose TorchScript does not load
        raise UserError(f"{path}: the TorchScript module does not load ({str(exc).strip().splitlines()[0][:120] if str(exc).strip() else type(exc).__name__})") from None
    module.eval()
    _smoke_test(module, meta, path)
    return module, meta


def _smoke_test(module: torch.jit.ScriptModule, meta: dict[str, Any], path: Path) -> None:
    """One step on a blank frame: the interface of docs/architecture.md, with the shapes it promises."""
    import torch

    size, channels = int(meta["image_size"]), int(meta["channels"])
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*deprecated.*")
            h, c = module.initial_state()
            p, h2, c2, energies, generated = module.step(torch.zeros(1, channels, size, size), h, c)
    except Exception as exc:
        raise UserError(f"{path}: the model does not run one step ({str(exc).strip().splitlines()[0][:120] if str(exc).strip() else type(exc).__name__})") from None
    shapes = (tuple(p.shape), tuple(h2.shape) == tuple(h.shape), tuple(energies.shape), tuple(generated.shape))
    if shapes != ((1,), True, (1, 3), (1, channels, size, size)) or not bool(torch.isfinite(p).all()):
        raise UserError(f"{path}: the model's step returns {shapes}, not the walkaid-model/1 interface")


@functools.cache  # the CPU does not change while the process runs: probe each engine once
def full_range_exact(engine: str) -> bool:
    """Does ``engine`` compute int8 convolutions over full-range (0..255) uint8 activations exactly here?

    CPUs without VNNI multiply uint8 by int8 in pairs summed into int16 (vpmaddubsw), which
    overflows for full-range activations; that is why engines default to a 7-bit range. This
    probe runs the worst case (every activation 255, every weight 127) through a quantized
    Conv2d shaped like the model's and compares it with the exact sum.
    """
    import torch
    from torch.ao.nn.quantized import Conv2d as QuantizedConv2d

    if engine not in torch.backends.quantized.supported_engines or engine == "none":
        return False
    previous = torch.backends.quantized.engine
    try:
        torch.backends.quantized.engine = engine
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*deprecated.*")
            c_in, c_out = 32, 64
            x = torch.quantize_per_tensor(torch.full((1, c_in, 8, 8), 255.0), 1.0, 0, torch.quint8)
            w = torch.quantize_per_tensor(torch.full((c_out, c_in, 4, 4), 127.0), 1.0, 0, torch.qint8)
            conv = QuantizedConv2d(c_in, c_out, 4, 2, 1)
            conv.set_weight_bias(w, None)
            exact = 255.0 * 127.0 * c_in * 16  # a centre output sees the whole kernel
            conv.scale, conv.zero_point = exact / 200.0, 0
            centre = conv(x).dequantize()[0, :, 1:3, 1:3]
            return bool(torch.allclose(centre, torch.full_like(centre, exact), rtol=0.01))
    finally:
        torch.backends.quantized.engine = previous
