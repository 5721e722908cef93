"""The run directory: everything needed to see, resume and reproduce one training run.

    RUN/config.yaml           the training config (commented; `--config RUN/config.yaml` repeats the run)
    RUN/run.json              dataset path + fingerprint, device, versions, command lines
    RUN/checkpoints/*.ckpt    one resumable checkpoint per stage (complete or in progress)
    RUN/logs/*.csv            losses per step / epoch, one file per stage
    RUN/samples/*.png         fixed-noise GAN grids per epoch, InvGen reconstructions
    RUN/cache/                precomputed frozen features (float16 memmaps; safe to delete)
    RUN/*.json, RUN/*.md      stage reports; summary.json / summary.md at the end of `train all`
    RUN/gonet.ckpt, RUN/gonet-t.ckpt   the final combined checkpoints (walkaid.checkpoint.load_nets)

Only rank 0 writes (see distributed.py).
"""

from __future__ import annotations

import csv
import json
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from walkaid import __version__
from walkaid.errors import UserError
from walkaid.outdir import atomic_file, atomic_write_text, make_dir, require_empty_dir
from walkaid.train.config import TrainConfig, config_yaml, parse_train_config
from walkaid.train.data import Dataset
from walkaid.train.distributed import DistInfo


class Run:
    def __init__(self, path: Path, is_main: bool = True):
        self.path, self.is_main = Path(path), is_main

    @classmethod
    def create(cls, path: str | Path, cfg: TrainConfig, ds: Dataset, device: str, is_main: bool = True) -> "Run":
        path = Path(path)
        if is_main:
            require_empty_dir(path, f"choose a new --out, or --resume {path}")
            make_dir(path)
            (path / "config.yaml").write_text(config_yaml(cfg))
        run = cls(path, is_main)
        run.update_info(
            dataset=str(ds.path.resolve()),
            data_fingerprint=ds.fingerprint,
            config_dataset=cfg.dataset,  # as config.yaml says it (--data may have overridden it): an edit there is seen
            data={"image_size": ds.image_size, "channels": ds.channels, "layout": ds.layout,
                  "counts": {k: len(s) for k, s in ds.splits.items()}},
            created=time.strftime("%Y-%m-%d %H:%M:%S"),
            walkaid_version=__version__,
            python=platform.python_version(),
            torch=__import__("torch").__version__,
        )
        return run

    @classmethod
    def open(cls, path: str | Path, is_main: bool = True) -> tuple["Run", TrainConfig]:
        path = Path(path)
        if not path.exists():
            raise UserError(f"{path}: no such folder (a training run is the folder `walkaid train all --out RUN` made)")
        if not (path / "config.yaml").is_file() or not (path / "run.json").is_file():
            raise UserError(f"{path}: not a walkaid training run (no config.yaml / run.json)")
        cfg = parse_train_config((path / "config.yaml").read_text(), str(path / "config.yaml"))
        return cls(path, is_main), cfg

    @property
    def info(self) -> dict:
        return self.read_json("run.json") or {}

    def update_info(self, **items) -> None:
        if self.is_main:
            info = self.info
            info.update(items)
            self.write_json("run.json", info)

    def note_command(self, argv: list[str], device: str) -> None:
        info = self.info
        self.update_info(commands=info.get("commands", []) + [{"argv": argv, "device": device, "at": time.strftime("%Y-%m-%d %H:%M:%S")}])

    def checkpoint(self, name: str) -> Path:
        return self.path / "checkpoints" / f"{name}.ckpt"

    def log(self, stage: str, row: dict) -> None:
        """Append one row to logs/STAGE.csv (the header is the first row's keys)."""
        if not self.is_main:
            return
        file = self.path / "logs" / f"{stage}.csv"
        file.parent.mkdir(parents=True, exist_ok=True)
        new = not file.exists()
        with file.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})

    def rewind_log(self, stage: str, keep) -> None:
        """Drop the rows of logs/STAGE.csv that ``keep(row)`` rejects: what a stopped stage logged
        after its last checkpoint, which the resumed stage logs again."""
        file = self.path / "logs" / f"{stage}.csv"
        if not self.is_main or not file.is_file():
            return
        with file.open(newline="") as f:
            reader = csv.DictReader(f)
            fields, rows = reader.fieldnames, list(reader)
        kept = [row for row in rows if keep(row)]
        if len(kept) == len(rows) or not fields:
            return
        with atomic_file(file) as tmp, tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(kept)

    def write_json(self, name: str, obj) -> None:
        if self.is_main:
            atomic_write_text(self.path / name, json.dumps(obj, indent=2, default=float) + "\n")

    def write_text(self, name: str, text: str) -> None:
        if self.is_main:
            atomic_write_text(self.path / name, text)

    def read_json(self, name: str) -> dict | None:
        file = self.path / name
        if not file.is_file():
            return None
        try:
            data = json.loads(file.read_text())
        except (ValueError, UnicodeDecodeError) as exc:
            raise UserError(f"{file}: damaged ({exc}); the run cannot be resumed from it (start a new --out)") from None
        if not isinstance(data, dict):
            raise UserError(f"{file}: damaged (not a JSON object); the run cannot be resumed from it (start a new --out)")
        return data

    def save_grid(self, images, name: str, columns: int = 8) -> None:
        """Float images (B, C, S, S) in [-1, 1] -> samples/NAME.png; stereo shows left | right."""
        if not self.is_main:
            return
        import cv2

        x = ((images.detach().cpu().clamp(-1, 1) + 1) * 127.5).round().byte().permute(0, 2, 3, 1).numpy()
        if x.shape[-1] == 6:
            x = np.concatenate([x[..., :3], x[..., 3:]], axis=2)
        elif x.shape[-1] != 3:
            x = np.repeat(x[..., :1], 3, axis=-1)
        b, h, w, _ = x.shape
        rows = -(-b // columns)
        grid = np.zeros((rows * (h + 2), columns * (w + 2), 3), np.uint8)
        for i, img in enumerate(x):
            r, c = divmod(i, columns)
            grid[r * (h + 2) + 1 : r * (h + 2) + 1 + h, c * (w + 2) + 1 : c * (w + 2) + 1 + w] = img
        file = self.path / "samples" / f"{name}.png"
        file.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(file), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))


@dataclass
class Context:
    """What every stage gets: the run, its config, the dataset, the device, the process group."""

    run: Run
    cfg: TrainConfig
    ds: Dataset
    device: "torch.device"  # noqa: F821
    dist: DistInfo = DistInfo()
    progress: bool = True

    def checkpoint_extra(self, **items) -> dict:
        """What every checkpoint records besides its nets: the config, the dataset's fingerprint and its
        view (the part of the fisheye the network sees, None for the whole lens), which the export
        writes into the model file for the live loop."""
        return {"train_config": self.cfg.model_dump(), "data_fingerprint": self.ds.fingerprint,
                "view": self.ds.meta.get("view"), **items}

    def completed(self, stage: str) -> dict:
        """The checkpoint of a finished stage, or a UserError saying which stage to run first."""
        from walkaid.checkpoint import load_checkpoint

        file = self.run.checkpoint(stage)
        payload = load_checkpoint(file) if file.is_file() else None
        if payload is None or not payload.get("complete"):
            raise UserError(f"{self.run.path}: stage {stage} is not complete (run `walkaid train {stage} --resume {self.run.path}` first)")
        self.check_fingerprint(payload, file)
        return payload

    def resumable(self, stage: str) -> dict | None:
        """The checkpoint a stage continues from, if any."""
        from walkaid.checkpoint import load_checkpoint

        file = self.run.checkpoint(stage)
        if not file.is_file():
            return None
        payload = load_checkpoint(file)
        self.check_fingerprint(payload, file)
        return payload

    def check_fingerprint(self, payload: dict, file: Path) -> None:
        """The checkpoint must come from this dataset and these network sizes (config.yaml's model section)."""
        saved, now = (payload.get("train_config") or {}).get("model") or {}, self.cfg.model.model_dump()
        changed = [f"model.{k}: {saved[k]} there, {now[k]} in config.yaml" for k in now if k in saved and saved[k] != now[k]]
        if changed:
            raise UserError(f"{file}: {'; '.join(changed)} (a resumed run keeps its network sizes; change them in a new --out)")
        if payload.get("data_fingerprint") != self.ds.fingerprint:
            raise UserError(
                f"{file}: trained on dataset {str(payload.get('data_fingerprint'))[:12]}..., but {self.ds.path} is "
                f"{self.ds.fingerprint[:12]}... (resume with the dataset the run started with)"
            )
