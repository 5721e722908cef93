"""What every training loop shares: seeded data order, checkpoint timing, a clean stop.

- The data order of an epoch is a permutation seeded from (seed, epoch), so a resumed run
  sees exactly the batches it would have seen, and batch ``k`` of an epoch is the same set
  of frames for any number of processes (each rank takes every ``world``-th frame of it).
- Ctrl-C or SIGTERM sets a flag; the loop saves a checkpoint at the end of the current step
  and stops (:class:`Interrupted`). A second Ctrl-C stops at once.
- Noise and other randomness inside a step come from generators seeded from (seed, step).
"""

from __future__ import annotations

import random
import signal
import time
from contextlib import contextmanager
from typing import Iterator

import numpy as np
import torch

from walkaid.runtime.signals import catch


class StopFlag:
    def __init__(self) -> None:
        self.requested = False
        self.signal_name = ""


STOP = StopFlag()


class Interrupted(KeyboardInterrupt):
    """Raised after the checkpoint of an interrupted run is written: the CLI exits 128 + the signal's
    number, as for any stopped command (Ctrl-C 130, SIGTERM 143)."""

    def __init__(self, message: str):
        super().__init__(message)
        self.exit_code = 128 + getattr(signal.Signals, STOP.signal_name or "SIGINT", signal.SIGINT).value


@contextmanager
def graceful_stop() -> Iterator[StopFlag]:
    """SIGINT / SIGTERM -> STOP.requested; the loops checkpoint and raise Interrupted."""
    previous = {}

    def handler(signum, _frame):
        if STOP.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        STOP.requested, STOP.signal_name = True, signal.Signals(signum).name

    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = catch(sig, handler)
    except ValueError:  # not the main thread (e.g. a test runner thread): no handlers
        pass
    try:
        yield STOP
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        STOP.requested, STOP.signal_name = False, ""


def stop_if_requested(dist, where: str, saved: str) -> None:
    """Raise :class:`Interrupted` when Ctrl-C or SIGTERM came (on any rank), for loops that save their own
    checkpoints (the classifier heads) and between stages; ``saved`` says what a resume keeps."""
    from walkaid.train.distributed import agree

    if agree(dist, STOP.requested):
        raise Interrupted(f"{where}: stopped by {STOP.signal_name or 'request'}; {saved}")


def epoch_order(n: int, seed: int, epoch: int) -> np.ndarray:
    """The permutation of ``n`` items used in ``epoch``; depends on nothing else."""
    return np.random.default_rng([seed, epoch]).permutation(n)


def epoch_batches(n: int, batch_size: int, seed: int, epoch: int, start: int = 0, rank: int = 0, world: int = 1):
    """Yield (batch number, this rank's indices, global batch size) for batches ``start``... of ``epoch``.

    The last, smaller batch is dropped when it holds fewer than 2 items (BatchNorm needs 2).
    """
    order = epoch_order(n, seed, epoch)
    for b in range(start, batches_per_epoch(n, batch_size)):
        batch = order[b * batch_size : (b + 1) * batch_size]
        yield b, batch[rank::world], len(batch)


def batches_per_epoch(n: int, batch_size: int) -> int:
    return n // batch_size + (1 if n % batch_size >= 2 else 0)


def step_generator(seed: int, step: int, salt: int = 0) -> torch.Generator:
    """A torch generator for the randomness of one optimizer step."""
    return torch.Generator().manual_seed(int(np.random.default_rng([seed, step, salt]).integers(2**62)))


class CheckpointTimer:
    """Due every ``every_steps`` steps or ``every_minutes`` minutes, whichever comes first."""

    def __init__(self, every_steps: int, every_minutes: float):
        self.every_steps, self.every_s = every_steps, every_minutes * 60
        self.last_step, self.last_time = 0, time.monotonic()

    def due(self, step: int) -> bool:
        return step - self.last_step >= self.every_steps or time.monotonic() - self.last_time >= self.every_s

    def reset(self, step: int) -> None:
        self.last_step, self.last_time = step, time.monotonic()


def rng_state() -> dict:
    """The global RNG states, in types that torch.load(weights_only=True) accepts."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos), "has_gauss": int(has_gauss), "cached": float(cached)},
        "python": random.getstate(),
    }


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    random.setstate(tuple(state["python"]))


def train_epochs(ctx, state: dict, *, desc: str, n: int, batch_size: int, epochs: int, max_minutes: float | None,
                 step_fn, save_fn, epoch_end_fn=None, seed: int | None = None) -> str:
    """The resumable epoch/batch loop that the long stages share.

    ``state`` ({"step", "epoch", "batch", "elapsed_s"}, from the checkpoint) is advanced in
    place. ``step_fn(epoch, indices, step, global_size) -> losses`` does one optimizer step on
    this rank's share of a batch of ``global_size`` items; ``save_fn()`` writes the checkpoint from ``state``;
    ``epoch_end_fn(epoch) -> dict`` runs after each epoch (sample grids, validation; a true
    "early_stop" ends training); ``seed`` orders the data (default: the config's). Returns why it stopped: "epochs", "time" or "patience". Ctrl-C / SIGTERM: checkpoint, then Interrupted.
    """
    from tqdm import tqdm

    from walkaid.train.distributed import agree

    per_epoch = batches_per_epoch(n, batch_size)
    if state["step"] or state["epoch"]:  # resumed: the rows logged after the checkpoint are logged again
        ctx.run.rewind_log(desc, lambda row: int(row["step"]) <= state["step"])
        ctx.run.rewind_log(f"{desc}-epochs", lambda row: int(row["epoch"]) < state["epoch"])
    timer = CheckpointTimer(ctx.cfg.checkpoint.every_steps, ctx.cfg.checkpoint.every_minutes)
    timer.reset(state["step"])
    bar = tqdm(total=epochs * per_epoch, initial=state["epoch"] * per_epoch + state["batch"], desc=desc,
               unit="batch", disable=not (ctx.progress and ctx.dist.is_main), dynamic_ncols=True)
    started, elapsed_before = time.monotonic(), state["elapsed_s"]
    stopped_by = "epochs"
    try:
        while state["epoch"] < epochs:
            epoch = state["epoch"]
            for b, indices, global_size in epoch_batches(n, batch_size, ctx.cfg.seed if seed is None else seed, epoch, state["batch"], ctx.dist.rank, ctx.dist.world):
                losses = step_fn(epoch, indices, state["step"], global_size)
                state["step"] += 1
                state["batch"] = b + 1
                state["elapsed_s"] = elapsed_before + time.monotonic() - started
                bar.update(1)
                bar.set_postfix({k: f"{v:.4f}" for k, v in losses.items()}, refresh=False)
                ctx.run.log(desc, {"step": state["step"], "epoch": epoch, **losses})
                if agree(ctx.dist, STOP.requested):
                    save_fn()
                    raise Interrupted(f"{desc}: stopped by {STOP.signal_name or 'request'} at step {state['step']}; checkpoint saved")
                if timer.due(state["step"]):
                    save_fn()
                    timer.reset(state["step"])
            extra = dict(epoch_end_fn(epoch) or {}) if epoch_end_fn else {}
            early_stop = bool(extra.pop("early_stop", False))
            if extra:
                ctx.run.log(f"{desc}-epochs", {"epoch": epoch, "step": state["step"], **extra})
                bar.write(f"{desc} epoch {epoch}: " + ", ".join(f"{k} {v:.4f}" for k, v in extra.items()))
            state["epoch"], state["batch"] = epoch + 1, 0
            state["elapsed_s"] = elapsed_before + time.monotonic() - started
            save_fn()
            timer.reset(state["step"])
            if early_stop:
                stopped_by = "patience"
                break
            if max_minutes is not None and agree(ctx.dist, state["elapsed_s"] >= max_minutes * 60) and state["epoch"] < epochs:
                stopped_by = "time"
                break
    finally:
        bar.close()
    return stopped_by
