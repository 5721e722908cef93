"""Stage 5: GONet+T (GONet+TS on 6-channel stereo datasets), the LSTM temporal head.

Training sequences are T consecutive frames of one walk (``temporal.seq_len``), one starting
every ``seq_stride`` frames; targets are the re-annotation's per-frame targets (hand labels,
automatic positives, GONet's probabilities). The loss of one sequence is

    lambda * sum_i |y_i - y'_i| + (1 - lambda) * sum_i |y'_(i+1) - y'_i|,   lambda = 0.5

or, with ``temporal.fit_loss: bce``, the binary cross-entropy in place of |y_i - y'_i|: through
the sigmoid, |y - y'| stops teaching on a frame the head is sure of, right or wrong, and drives
the output to 0 or 1, where a probability should say how sure it is. The fit term is weighted
so that traversable and untraversable frames count the same (``temporal.balance``, on by
default: walks are mostly free space, and unweighted the head learns to answer "traversable"
always).

The feature extractor is frozen: its features come from the run's feature cache (with the
train split's augmented copies, ``augment.feature_copies``); the three reducing Linear
layers, the LSTM and the output layer train. Validation and test run the LSTM over whole
walks from the initial state, as the live loop does, and score the labelled frames (early
stopping on the validation mean of the fit term).

With ``temporal.carry_state`` the head trains as it runs: a batch is ``batch_size`` whole
walks, cut into chunks of ``seq_len`` frames (the first chunk of an epoch shorter by a seeded
offset, so the cuts move), and the LSTM state is carried from one chunk to the next
(truncated back-propagation: detached at each cut, one optimizer step per chunk). The paper's
independent sequences start from the initial state, a state the live loop is in only at the
first frame of a walk. With ``temporal.truth_targets`` the targets are the simulator's truth
wherever a frame has it.

With ``temporal.members`` K > 1, K heads train on the same targets from different seeds
(initialisation, data order, chunk cuts; checkpoints ``temporal-member{m}``) and are merged into
one head whose logit is their mean (``merge_temporal_heads``): an ordinary TemporalHead, so
export and the live loop are unchanged. Single heads of one recipe differ a lot from seed to
seed; the merge averages that out (the model card compares single heads with one merge).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from walkaid.checkpoint import build_net, save_checkpoint
from walkaid.errors import UserError
from walkaid.nets import Features, GONetTConfig, TemporalHead, merge_temporal_heads
from walkaid.train.classifier import accuracy, balancing_weights, eval_frames, split_scores, train_hazards, type_balancing_weights
from walkaid.train.data import Split
from walkaid.train.distributed import barrier, wrap
from walkaid.train.features import FeatureStore, StackedStores, run_feature_stores, train_stores
from walkaid.train.loop import rng_state, set_rng_state, train_epochs
from walkaid.train.run import Context


def consecutive_runs(split: Split) -> list[np.ndarray]:
    """Index ranges of consecutive frames of one walk (a walk, unless frames are missing)."""
    breaks = np.flatnonzero((split.walk[1:] != split.walk[:-1]) | (split.frame[1:] != split.frame[:-1] + 1)) + 1
    return [r for r in np.split(np.arange(len(split)), breaks) if len(r)]


def sequence_starts(split: Split, length: int, stride: int) -> np.ndarray:
    """First frames of the training sequences: ``length`` consecutive frames of one walk, every ``stride``."""
    return split.sequences(length)[::stride, 0]


def walk_streams(split: Split, copies: int) -> list[np.ndarray]:
    """Every walk of the split, in each of its ``copies`` (original, augmented...), as stacked-store indices."""
    runs = consecutive_runs(split)
    return [run + c * len(split) for c in range(copies) for run in runs]


class _Sequences(nn.Module):
    """(B*T) frames' features (+ LSTM state) -> (B, T) probabilities and the state: a forward() for DDP to wrap."""

    def __init__(self, head: TemporalHead):
        super().__init__()
        self.head = head

    def forward(self, features: Features, batch: int, state=None):
        embedded = self.head.embed(features).view(batch, -1, self.head.lstm.input_size)  # (B, T, 10k)
        return self.head.forward_embedded(embedded, state)  # (B, T), state


@torch.no_grad()
def stream(head: TemporalHead, store: FeatureStore, split: Split, device) -> np.ndarray:
    """Probability of every frame, the LSTM run over each walk from the initial state."""
    head.eval()
    p = np.zeros(len(split), np.float32)
    for run in consecutive_runs(split):
        embedded = torch.cat([head.embed(store.get(run[s : s + 256], head.keys, device)) for s in range(0, len(run), 256)])
        p[run] = head.forward_embedded(embedded.unsqueeze(0))[0][0].cpu().numpy()
    head.train()
    return p


def fit_term(p: torch.Tensor, y: torch.Tensor, kind: str = "l1") -> torch.Tensor:
    """Per frame: |y - y'| (``l1``, the paper's) or the binary cross-entropy (``bce``); the shape of ``p``.

    Through the sigmoid, |y - y'| has the gradient p (1 - p) on the logit, which vanishes on a frame
    the head has become sure of, right or wrong; the cross-entropy's is p - y.
    """
    if kind == "l1":
        return (y - p).abs()
    if kind == "bce":
        return F.binary_cross_entropy(p, y, reduction="none")
    raise ValueError(f"fit loss must be l1 or bce, got {kind!r}")


def temporal_loss(p: torch.Tensor, y: torch.Tensor, lam: float, weight: torch.Tensor | None = None,
                  fit_loss: str = "l1") -> torch.Tensor:
    """Per sequence: lambda * sum w fit(y, y') + (1 - lambda) * sum |y'(i+1) - y'(i)|; (B,).

    ``weight`` (B, T) weighs each frame's fit term (None: all 1, the paper's loss); ``fit_loss``
    names the fit term (:func:`fit_term`; ``l1`` is the paper's |y - y'|).
    """
    fit = fit_term(p, y, fit_loss)
    if weight is not None:
        fit = weight * fit
    return lam * fit.sum(1) + (1 - lam) * (p[:, 1:] - p[:, :-1]).abs().sum(1)


def training_targets(ctx: Context) -> np.ndarray:
    """One target per frame of the stacked train stores: the re-annotation's, or the truth where it exists."""
    train = ctx.ds.splits["train"]
    targets = np.asarray(ctx.completed("reannotate")["targets"], np.float32).copy()
    if ctx.cfg.temporal.truth_targets:
        known = np.asarray(train.truth) >= 0
        targets[known] = np.asarray(train.truth)[known]
    return np.tile(targets, 1 + ctx.cfg.augment.feature_copies)


@dataclass
class _Inputs:
    """What every head of the stage trains and is scored on (one GONet+T, or each member of an ensemble)."""

    targets: torch.Tensor  # one per frame of the stacked train stores
    weights: torch.Tensor | None  # the fit term's per-frame weights (None: all 1)
    stores: dict[str, FeatureStore]
    train_store: StackedStores
    starts: np.ndarray  # first frames of the independent training sequences
    streams: list[np.ndarray]  # whole walks, for carry_state
    val_idx: np.ndarray
    val_y: np.ndarray


def _inputs(ctx: Context) -> _Inputs:
    st = ctx.cfg.temporal
    targets = torch.as_tensor(training_targets(ctx)).to(ctx.device)
    if st.balance and st.balance_types:
        hazard = train_hazards(ctx, np.arange(len(targets)))
        weights = type_balancing_weights(targets, torch.from_numpy(hazard.astype(np.int64)).to(ctx.device))
    else:
        weights = balancing_weights(targets) if st.balance else None
    stores = run_feature_stores(ctx)
    train = ctx.ds.splits["train"]
    copies = 1 + ctx.cfg.augment.feature_copies
    starts = np.concatenate([sequence_starts(train, st.seq_len, st.seq_stride) + c * len(train) for c in range(copies)])
    if not len(starts):
        raise UserError(f"{ctx.ds.path}: no walk in the train split has {st.seq_len} consecutive frames (lower temporal.seq_len)")
    val_idx, val_y = eval_frames(ctx.ds.splits["val"])
    return _Inputs(targets, weights, stores, train_stores(ctx, stores), starts, walk_streams(train, copies), val_idx, val_y)


def _fit_head(ctx: Context, d: _Inputs, name: str, seed: int, *, mark_complete: bool) -> tuple[TemporalHead, dict]:
    """Train one head from ``seed`` (initialisation, data order, chunk cuts), resumable in checkpoint ``name``.

    Returns the head at its best validation epoch and how its training went. ``mark_complete``
    marks the checkpoint complete (an ensemble member's; the stage's own is completed by the caller).
    """
    st, m = ctx.cfg.temporal, ctx.cfg.model
    resumed = ctx.resumable(name)
    if resumed is not None and resumed.get("complete"):
        return build_net(resumed["nets"]["temporal"]).to(ctx.device), resumed["summary"]
    longest = max(len(s) for s in d.streams)
    val = ctx.ds.splits["val"]

    torch.manual_seed(seed + 5)
    head = TemporalHead(GONetTConfig(image_size=m.image_size, channels=ctx.ds.channels, width=m.width, latent=m.latent,
                                     features=st.features, reduced=st.reduced, hidden=st.hidden)).to(ctx.device)
    state = {"step": 0, "epoch": 0, "batch": 0, "elapsed_s": 0.0}
    best = {"val_loss": float("inf"), "epoch": -1, "state_dict": {k: v.clone() for k, v in head.state_dict().items()}}
    opt = torch.optim.AdamW(head.parameters(), lr=st.lr, weight_decay=st.weight_decay)
    if resumed is not None:
        head.load_state_dict(resumed["nets"]["temporal"]["state_dict"])
        opt.load_state_dict(resumed["optimizers"]["temporal"])
        set_rng_state(resumed["rng"])
        state, best = {k: resumed[k] for k in state}, resumed["best"]
    model = wrap(_Sequences(head), ctx.dist, ctx.device)
    offsets = np.arange(st.seq_len)

    def fit(frames: np.ndarray, lstm_state, global_size: int, mask: np.ndarray | None = None):
        """One optimizer step on frames (b, T); returns the per-frame loss and the LSTM state after it."""
        b = len(frames)
        p, lstm_state = model(d.train_store.get(frames.reshape(-1), head.keys, ctx.device), b, lstm_state)  # (b, T)
        at = torch.from_numpy(frames.reshape(-1)).to(ctx.device)
        y = d.targets[at].view(b, -1)
        w = torch.ones_like(y) if d.weights is None else d.weights[at].view(b, -1)
        if mask is not None:
            w = w * torch.from_numpy(mask).to(w)
        per_sequence = temporal_loss(p, y, st.lam, w, st.fit_loss)
        loss = per_sequence.sum() * ctx.dist.world / global_size  # DDP's average = the global batch mean
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return per_sequence.mean().item() / frames.shape[1], tuple(t.detach() for t in lstm_state)

    def step(epoch: int, local: np.ndarray, step: int, global_size: int) -> dict:
        frames = d.starts[local][:, None] + offsets  # (b, T)
        return {"loss": fit(frames, None, global_size)[0]}

    def carried_step(epoch: int, local: np.ndarray, step: int, global_size: int) -> dict:
        """Whole walks, chunk after chunk, the state carried (padding repeats a walk's last frame, unweighted)."""
        group = [d.streams[i] for i in local]
        frames = np.stack([np.pad(s, (0, longest - len(s)), mode="edge") for s in group])  # (b, L)
        mask = (np.arange(longest)[None, :] < np.array([len(s) for s in group])[:, None]).astype(np.float32)
        cuts = [0, *range(int(np.random.default_rng([seed, epoch, 7]).integers(1, st.seq_len + 1)), longest, st.seq_len), longest]
        lstm_state, losses = None, []
        for a, b in zip(cuts[:-1], cuts[1:]):
            loss, lstm_state = fit(frames[:, a:b], lstm_state, global_size, mask[:, a:b])
            losses.append(loss)
        return {"loss": float(np.mean(losses))}

    def epoch_end(epoch: int) -> dict:
        p = stream(head, d.stores["val"], val, ctx.device)[d.val_idx]
        val_loss = float(fit_term(torch.from_numpy(p), torch.from_numpy(d.val_y.astype(np.float32)), st.fit_loss).mean()) if len(d.val_idx) else 0.0
        if val_loss < best["val_loss"] - 1e-7:
            best.update(val_loss=val_loss, epoch=epoch, state_dict={k: v.detach().clone() for k, v in head.state_dict().items()})
        return {"val_loss": val_loss, "val_accuracy": accuracy(p, d.val_y, ctx.cfg.classifier.threshold) or 0.0,
                "early_stop": epoch - best["epoch"] >= st.patience}

    def save(complete: bool = False, summary: dict | None = None) -> None:
        if ctx.dist.is_main:
            save_checkpoint(
                ctx.run.checkpoint(name), stage="temporal" if name == "temporal" else "temporal-member", nets={"temporal": ("temporal", head)},
                **ctx.checkpoint_extra(**state, optimizers={"temporal": opt.state_dict()}, rng=rng_state(), best=best,
                                       complete=complete, summary=summary),
            )
        barrier(ctx.dist)

    items = len(d.streams) if st.carry_state else len(d.starts)
    box = None if st.max_minutes is None else st.max_minutes / st.members  # the stage's time box, shared by its heads
    stopped_by = train_epochs(ctx, state, desc=name, n=items, batch_size=st.batch_size, epochs=st.epochs,
                              max_minutes=box, step_fn=carried_step if st.carry_state else step,
                              save_fn=save, epoch_end_fn=epoch_end, seed=seed)
    head.load_state_dict(best["state_dict"])
    info = {"seed": seed, "epochs": state["epoch"], "steps": state["step"], "best_epoch": best["epoch"],
            "stopped_by": stopped_by, "elapsed_s": round(state["elapsed_s"], 1), "val_loss": best["val_loss"]}
    if mark_complete:
        save(complete=True, summary=info)
    return head, info


def train_temporal(ctx: Context) -> dict:
    """GONet+T: one head, or ``temporal.members`` heads from different seeds merged into one (their mean logit)."""
    resumed = ctx.resumable("temporal")
    if resumed is not None and resumed.get("complete"):
        return resumed["summary"]
    st, seed = ctx.cfg.temporal, ctx.cfg.seed
    d = _inputs(ctx)
    val, test = ctx.ds.splits["val"], ctx.ds.splits["test"]
    test_idx, test_y = eval_frames(test)
    threshold = ctx.cfg.classifier.threshold

    def scores(head: TemporalHead) -> dict:
        return {**split_scores(stream(head, d.stores["val"], val, ctx.device)[d.val_idx], d.val_y, threshold, "val"),
                **split_scores(stream(head, d.stores["test"], test, ctx.device)[test_idx], test_y, threshold, "test")}

    if st.members == 1:
        head, info = _fit_head(ctx, d, "temporal", seed, mark_complete=False)
        members = []
    else:  # member m trains from seed + 1000 m, so member 0 is the single head of the same config
        fitted = [_fit_head(ctx, d, f"temporal-member{i}", seed + 1000 * i, mark_complete=True) for i in range(st.members)]
        members = [{**info, **scores(h)} for h, info in fitted]
        head = merge_temporal_heads([h for h, _ in fitted]).to(ctx.device)
        p = stream(head, d.stores["val"], val, ctx.device)[d.val_idx]
        val_loss = float(fit_term(torch.from_numpy(p), torch.from_numpy(d.val_y.astype(np.float32)), st.fit_loss).mean()) if len(d.val_idx) else 0.0
        info = {"epochs": max(r["epochs"] for r in members), "steps": sum(r["steps"] for r in members),
                "best_epoch": None, "stopped_by": ", ".join(sorted({r["stopped_by"] for r in members})),
                "elapsed_s": round(sum(r["elapsed_s"] for r in members), 1), "val_loss": val_loss}  # per head: member_heads
    summary = {
        "variant": "GONet+TS" if ctx.ds.channels == 6 else "GONet+T", "sequences": int(len(d.starts)), "walks": len(d.streams),
        "carry_state": st.carry_state, "truth_targets": st.truth_targets, "features": st.features, "seq_len": st.seq_len,
        "lambda": st.lam, **{k: v for k, v in info.items() if k != "seed"}, "fit_loss": st.fit_loss,
        "balance_types": st.balance and st.balance_types, "members": st.members, "member_heads": members,
        **scores(head), "test_frames": int(len(test_idx)),
    }
    ctx.run.write_json("temporal.json", summary)
    if ctx.dist.is_main:
        save_checkpoint(ctx.run.checkpoint("temporal"), stage="temporal", nets={"temporal": ("temporal", head)},
                        **ctx.checkpoint_extra(step=summary["steps"], epoch=summary["epochs"], complete=True, summary=summary))
    barrier(ctx.dist)
    return summary


def load_temporal(ctx: Context) -> TemporalHead:
    return build_net(ctx.completed("temporal")["nets"]["temporal"]).to(ctx.device).eval()
