"""``walkaid demo`` (what ``make demo`` runs): a simulated walk, replayed with the shipped model.

The walk (two minutes at belt height through a generated building with several kinds of
hazard) is simulated once and cached; later runs replay the cached walk. No camera and no
sound card: the audio goes to the recording backend (``audio.wav`` in the report folder).
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

from walkaid.errors import UserError
from walkaid.resources import cache_dir

log = logging.getLogger(__name__)

DEMO_CAMERA_HEIGHT_M = 1.0  # a belt-mounted camera


def shipped_model_path() -> Path:
    """The default config's model (models/gonet-t.fp32.pt), here or among the shipped models (walkaid.resources)."""
    from walkaid.config import ModelConfig
    from walkaid.runtime.model import resolve_model_path

    return resolve_model_path(ModelConfig().path)


def demo_walk(seed: int, duration_s: float) -> Path:
    """The cached demo walk for ``seed``, simulated now if it is not in the cache yet."""
    from walkaid.data.sim.simulate import SimSettings, cached_walk
    from walkaid.data.walk import open_walk

    from walkaid.data.sim import SIM_VERSION

    walk_dir = cache_dir() / f"demo-walk-{seed}-{duration_s:g}s-{SIM_VERSION}"
    if walk_dir.exists():
        try:
            open_walk(walk_dir)
            return walk_dir
        except UserError as exc:
            log.warning("cached demo walk unusable (%s); simulating it again", exc)
            shutil.rmtree(walk_dir)
    settings = SimSettings(seconds=duration_s, camera_height_m=DEMO_CAMERA_HEIGHT_M)
    walk_dir.parent.mkdir(parents=True, exist_ok=True)
    print(f"simulating a {duration_s:g} s walk (seed {seed}) once; it is cached in {walk_dir}")
    from tqdm import tqdm

    with tqdm(total=int(duration_s * settings.fps), unit="frame", desc="simulate", leave=False, disable=None) as bar:
        return cached_walk(walk_dir, seed, settings, progress=lambda done, total: bar.update(done - bar.n))


def run_demo(model_path: str | None = None, seed: int = 1, duration_s: float = 120.0, out_dir: str | None = None) -> int:
    from walkaid.config import WalkaidConfig
    from walkaid.replay.replay import run_replay
    from walkaid.replay.report import console_summary
    from walkaid.runtime.model import load_model, resolve_model_path

    from walkaid.data.sim_commands import MAX_SECONDS
    from walkaid.outdir import check_writable_dir, require_empty_dir

    if not 0 < duration_s <= MAX_SECONDS:  # NaN too
        raise UserError(f"--seconds must be > 0 and at most {MAX_SECONDS:.0f}, got {duration_s:g}")
    if seed < 0:
        raise UserError(f"--seed must be 0 or more, got {seed}")
    if out_dir:  # before minutes of simulation
        require_empty_dir(out_dir, "the demo never writes over a folder; name a new one", flag="--out")
        check_writable_dir(out_dir)
    model_file = resolve_model_path(model_path) if model_path else shipped_model_path()  # models/NAME from anywhere
    if model_path and not model_file.exists():
        raise UserError(f"--model {model_path}: no such model file (make one with `walkaid export`)")
    if not model_file.exists():
        raise UserError(f"{model_file}: the shipped model is not there yet (train and `walkaid export` it, or pass --model FILE)")
    model = load_model(model_file)  # a broken model fails before minutes of simulation
    walk = demo_walk(seed, duration_s)
    config = WalkaidConfig()
    config.model.path = str(model_file)
    config.audio.backend = "recording"
    out = Path(out_dir) if out_dir else cache_dir() / f"demo-report-{seed}"
    summary = run_replay(walk, out, config, model=model, force=out_dir is None)
    print(console_summary(summary, out))
    return 0
