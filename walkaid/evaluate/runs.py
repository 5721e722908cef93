"""Opening a trained run (``walkaid train``) and its dataset for evaluation.

The suites read a run through the training code's own Context (checkpoints, feature cache,
fingerprint check), so what is evaluated is exactly what was trained. Test frames and labels
are the training code's ``eval_frames`` (hand labels, else simulator truth).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from walkaid.errors import UserError


def code_hash(parts: tuple[str, ...], skip: tuple[str, ...] = ()) -> str:
    """A hash of torch's version and the source files under ``parts`` (paths from the repository root,
    files or folders; file names in ``skip`` left out): work cached by other code is not reused."""
    import hashlib

    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256(torch.__version__.encode())
    for part in parts:
        files = sorted((root / part).rglob("*.py")) if (root / part).is_dir() else [root / part]
        for f in files:
            if f.name not in skip:
                h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def open_run(run_dir: str | Path | None, data_dir: str | Path | None = None, *, need: tuple[str, ...] = ()):
    """A training Context for ``run_dir`` on its dataset (or ``data_dir``); checks ``need`` stages."""
    from walkaid.train.api import Context, Run, check_model_fits, open_dataset

    if run_dir is None:
        raise UserError("this suite needs a trained run: pass --run RUN (a `walkaid train all` folder)")
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: no such run folder (a `walkaid train all --out RUN` folder)")
    run, cfg = Run.open(run_dir)
    data = data_dir or run.info.get("dataset")
    if not data:
        raise UserError(f"{run_dir}/run.json names no dataset: pass --data DIR")
    ds = open_dataset(data)
    check_model_fits(ds, cfg.model.image_size, cfg.model.channels)
    ctx = Context(run, cfg, ds, torch.device("cpu"), progress=False)
    for stage in need:
        ctx.completed(stage)  # a UserError naming the stage to run first
    return ctx


def labelled(ctx, split: str) -> tuple[np.ndarray, np.ndarray]:
    """(indices, labels) of the frames ``split`` is scored on."""
    from walkaid.train.api import eval_frames

    idx, y = eval_frames(ctx.ds.splits[split])
    return idx, y.astype(np.float32)


def labelled_train_frames(ctx) -> tuple[np.ndarray, np.ndarray]:
    """(indices, labels) of the train frames the heads learn from, for baselines that read the split's images.

    ``labelled_train_set`` also counts the augmented feature copies (index ``c * len(train) + i``);
    a baseline trained on images takes each frame once, as it is in the dataset.
    """
    from walkaid.train.api import labelled_train_set

    idx, y = labelled_train_set(ctx)
    original = idx < len(ctx.ds.splits["train"])
    return idx[original], y[original]


def images(ctx, split: str, idx: np.ndarray) -> torch.Tensor:
    """uint8 (n, C, S, S) at the run's model size."""
    from walkaid.train.api import load_images

    return load_images(ctx.ds.splits[split], np.asarray(idx), ctx.cfg.model.image_size)


def subsample(idx: np.ndarray, y: np.ndarray, limit: int | None, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``limit`` frames, a seeded sample stratified by class, in index order."""
    if limit is None or len(idx) <= limit:
        return idx, y
    rng = np.random.default_rng(seed)
    keep = []
    for cls in (1, 0):
        members = np.flatnonzero((y > 0.5) == bool(cls))
        share = int(round(limit * len(members) / len(idx)))
        keep.append(rng.permutation(members)[:share])
    chosen = np.sort(np.concatenate(keep))
    return idx[chosen], y[chosen]


def frozen_gan(ctx):
    """The run's trained Gen, Dis and InvGen (frozen, eval mode)."""
    from walkaid.train.api import load_gan, load_invgen

    gen, dis = load_gan(ctx)
    return gen, dis, load_invgen(ctx)


def invgen_lambda(ctx) -> float:
    return float(ctx.completed("invgen").get("invgen_lambda", 0.0))


def fingerprints(ctx) -> dict[str, str]:
    return {"dataset": ctx.ds.fingerprint, "run": str(ctx.run.info.get("data_fingerprint", ""))}
