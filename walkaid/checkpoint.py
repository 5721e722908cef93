"""Checkpoints: weights plus the settings that rebuild each network from the file alone.

A checkpoint is a plain dict (see docs/architecture.md) saved with ``torch.save`` and loaded
with ``torch.load(weights_only=True)``, so opening one never runs code. Saving writes a
temporary file beside the target and renames it, so a half-written checkpoint never
replaces a good one.
"""

from __future__ import annotations

import dataclasses
import pickle
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch
from torch import nn

from walkaid import __version__
from walkaid.errors import UserError
from walkaid.outdir import atomic_file
from walkaid.nets import (
    ClassifierHead,
    Dis,
    GanConfig,
    Gen,
    GONetConfig,
    GONetTConfig,
    InvGen,
    TemporalHead,
)

FORMAT = "walkaid-checkpoint/1"
# The metadata entry of an exported model file (walkaid.modelfile.META_NAME, which reads those files; named here too so
# that this module, which walkaid.modelfile uses, need not import it back).
EXPORTED_META_NAME = "walkaid.json"
GONET_T_NETS = frozenset({"gen", "invgen", "dis", "temporal"})  # what `walkaid export` takes: a run's gonet-t.ckpt holds them

# kind -> (module class, settings dataclass)
NET_KINDS: dict[str, tuple[type[nn.Module], type]] = {
    "gen": (Gen, GanConfig),
    "invgen": (InvGen, GanConfig),
    "dis": (Dis, GanConfig),
    "classifier": (ClassifierHead, GONetConfig),
    "temporal": (TemporalHead, GONetTConfig),
}


def net_entry(kind: str, net: nn.Module) -> dict[str, Any]:
    """What a checkpoint stores for one network: its kind, settings and weights."""
    if kind not in NET_KINDS:
        raise ValueError(f"unknown net kind {kind!r}; known: {', '.join(NET_KINDS)}")
    return {"kind": kind, "config": dataclasses.asdict(net.cfg), "state_dict": net.state_dict()}


def build_net(entry: dict[str, Any]) -> nn.Module:
    """Rebuild a network from a checkpoint entry (settings + weights)."""
    module_class, config_class = NET_KINDS[entry["kind"]]
    net = module_class(config_class(**entry["config"]))
    net.load_state_dict(entry["state_dict"])
    return net


def save_checkpoint(path: str | Path, *, stage: str, nets: dict[str, tuple[str, nn.Module]], **extra: Any) -> Path:
    """Atomically write a checkpoint.

    ``nets`` maps a name to ``(kind, module)``, e.g. ``{"gen": ("gen", gen)}``. ``extra`` holds
    the rest: ``train_config``, ``step``, ``epoch``, ``data_fingerprint``, ``optimizers``, ``rng``...
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "walkaid_version": __version__,
        "stage": stage,
        "nets": {name: net_entry(kind, net) for name, (kind, net) in nets.items()},
        **extra,
    }
    with atomic_file(path) as tmp:
        torch.save(payload, tmp)
    return path


def _is_exported_model(path: Path) -> bool:
    """A TorchScript file with walkaid's metadata (``walkaid export``), not a ``torch.save`` checkpoint."""
    try:
        with zipfile.ZipFile(path) as archive:
            return any(n.endswith(f"/extra/{EXPORTED_META_NAME}") for n in archive.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def _is_torchscript(path: Path) -> bool:
    """A torch.jit.save archive (its compiled code and constants), which torch.load(weights_only=True) refuses."""
    try:
        with zipfile.ZipFile(path) as archive:
            return any(n.endswith("/constants.pkl") or "/code/" in n for n in archive.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def safe_torch_load(path: Path, what: str, made_by: str) -> Any:
    """``torch.load(path, weights_only=True)``, or one short UserError: ``PATH: not a readable WHAT: why``.

    torch's own messages run to paragraphs (with terminal colour codes), after a warning about
    pickle protocols; the file's first bytes tell a foreign file (``made_by`` says where the
    right one comes from) from a damaged torch file and from a pickle of Python objects.
    """
    try:
        with warnings.catch_warnings(record=True) as seen:  # kept back: a refusal says it better, in one line
            warnings.simplefilter("always")
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except MemoryError:
        raise
    except Exception as exc:  # truncated zip, pickle with code, not a torch file...
        raise UserError(f"{path}: not a readable {what}: {_why_unreadable(path, exc, made_by)}") from None
    for w in seen:  # a file that loads: what torch said about it is news, but its pickle-protocol note is not
        if not str(w.message).startswith("Detected pickle protocol"):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
    return payload


def _why_unreadable(path: Path, exc: Exception, made_by: str) -> str:
    try:
        with path.open("rb") as f:
            head = f.read(4)
    except OSError as err:
        return f"cannot be read ({err.strerror or err})"
    if not head:
        return "the file is empty"
    if not (head.startswith(b"PK\x03\x04") or head[:1] == b"\x80"):  # torch.save: a zip archive, or a legacy pickle
        return f"not a torch file ({made_by})"
    if _is_torchscript(path):
        return f"a TorchScript model (torch.jit.save), not tensors ({made_by})"
    if isinstance(exc, pickle.UnpicklingError):
        return "a pickle that the safe loader refuses (it takes only tensors and plain values)"
    return f"truncated or damaged ({type(exc).__name__})"


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint dict safely; a missing, truncated or foreign file is a UserError."""
    path = Path(path)
    if path.is_dir():  # e.g. --gan-from RUN: name the checkpoint in it
        inside = sorted(p.name for p in path.glob("*.ckpt"))
        hint = f"; it holds {', '.join(inside)}: name one, e.g. {path / inside[0]}" if inside else ""
        raise UserError(f"{path}: a folder, not a checkpoint file{hint}")
    if not path.is_file():
        raise UserError(f"{path}: no such checkpoint file")
    if _is_exported_model(path):
        raise UserError(f"{path}: an exported model file, not a checkpoint; fine-tuning and exporting read the "
                        f"checkpoint it was made from (its training run, or the .ckpt beside it)")
    payload = safe_torch_load(path, "walkaid checkpoint", "a checkpoint is the .ckpt that `walkaid train` writes")
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise UserError(f"{path}: not a walkaid checkpoint (format {found!r}, expected {FORMAT!r})")
    return payload


def load_nets(path: str | Path) -> dict[str, nn.Module]:
    """All networks of a checkpoint, rebuilt and in eval mode."""
    payload = load_checkpoint(path)
    try:
        return {name: build_net(entry).eval() for name, entry in payload["nets"].items()}
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise UserError(f"{path}: checkpoint networks do not match this walkaid version ({str(exc)[:120]})") from None
