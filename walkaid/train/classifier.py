"""Stage 3: GONet's classifier head on the small hand-labelled set, for every feature ablation.

MSE between the head's probability and the label, Adam, early stopping on the validation
loss (the weights of the best validation epoch are kept), decision threshold
``classifier.threshold`` (0.5). The frozen features come from the run's feature cache
(features.py), so each head trains in seconds. Results: RUN/classifier.json and .md; the
R+D+F head is the GONet used by re-annotation and saved in RUN/gonet.ckpt.

Under torchrun every rank takes its share of each global batch and the loss is scaled so the
averaged gradient is exactly that of the global batch (heads have no BatchNorm), which is
what the two-process test checks.
"""

from __future__ import annotations

import numpy as np
import torch

from walkaid import metrics
from walkaid.checkpoint import build_net, save_checkpoint
from walkaid.errors import UserError
from walkaid.nets import FEATURE_SETS, ClassifierHead, GONetConfig
from walkaid.train.data import Split
from walkaid.train.distributed import barrier, unwrap, wrap
from walkaid.train.features import FeatureStore, run_feature_stores, train_stores
from walkaid.train.loop import epoch_batches, stop_if_requested
from walkaid.train.run import Context


def eval_frames(split: Split) -> tuple[np.ndarray, np.ndarray]:
    """The frames a split is scored on and their labels: hand labels, else simulator truth."""
    idx = split.labelled
    if len(idx):
        return idx, split.hand_label[idx].astype(np.float32)
    idx = np.flatnonzero(split.truth >= 0)
    return idx, split.truth[idx].astype(np.float32)


def labelled_train_set(ctx: Context) -> tuple[np.ndarray, np.ndarray]:
    """The labelled train frames the heads learn from, and their labels.

    The paper's protocol: up to n_positive + n_negative hand-labelled frames, a seeded sample.
    With ``classifier.truth_labels``: every frame with a hand label or the simulator's truth.
    Indices count the train split's augmented copies too (``features.train_stores``): frame i
    of copy c is c * len(train) + i.
    """
    split, st = ctx.ds.splits["train"], ctx.cfg.classifier
    if st.truth_labels and (split.truth >= 0).any():
        idx = np.flatnonzero((split.hand_label >= 0) | (split.truth >= 0))
        y = np.where(split.hand_label[idx] >= 0, split.hand_label[idx], split.truth[idx]).astype(np.float32)
    else:
        idx, y = hand_labelled_sample(ctx)
    copies = 1 + ctx.cfg.augment.feature_copies
    return np.concatenate([idx + c * len(split) for c in range(copies)]), np.tile(y, copies)


def balancing_weights(targets: torch.Tensor) -> torch.Tensor:
    """Per-frame weights under which traversable (y >= 0.5) and untraversable frames weigh the same.

    Walks are mostly free space, so without them the cheapest fit is "always traversable".
    The mean weight stays 1.
    """
    positive = targets >= 0.5
    share = positive.float().mean().clamp(1e-3, 1 - 1e-3)
    return torch.where(positive, 0.5 / share, 0.5 / (1 - share))


def type_balancing_weights(targets: torch.Tensor, hazard: torch.Tensor) -> torch.Tensor:
    """:func:`balancing_weights`, with each kind of obstacle weighing the same within the untraversable frames.

    ``hazard`` (int, per frame): the dataset's index of what blocks the frame, -1 none. Among
    the untraversable frames each kind gets an equal share of their weight (a kind's frames
    share it evenly); untraversable frames of no known kind keep their class weight. The
    mean weight stays 1.
    """
    weights = balancing_weights(targets).clone()
    blocked = targets < 0.5
    kinds = hazard[blocked & (hazard >= 0)]
    if not len(kinds):
        return weights
    kind_ids, kind_counts = torch.unique(kinds, return_counts=True)
    class_weight = weights[blocked][0]
    known_frames = int(kind_counts.sum())
    for kind, count in zip(kind_ids.tolist(), kind_counts.tolist()):
        at = blocked & (hazard == kind)
        weights[at] = class_weight * known_frames / (len(kind_ids) * count)
    return weights


def train_hazards(ctx: Context, idx: np.ndarray) -> np.ndarray:
    """What blocks each of the stacked train frames ``idx`` (copies included), -1 none; refused without hazard.npy."""
    split = ctx.ds.splits["train"]
    if split.hazard is None:
        raise UserError(f"{ctx.ds.path}: balance_types needs to know what blocks each frame (hazard.npy, written by "
                        "`walkaid dataset build` from walks with truth; imported image sets have none): "
                        "build the dataset again from its walks, or set balance_types: false")
    return np.asarray(split.hazard)[idx % len(split)]


def hand_labelled_sample(ctx: Context) -> tuple[np.ndarray, np.ndarray]:
    """Up to n_positive + n_negative hand-labelled train frames, a seeded sample (the paper's 400 + 400)."""
    split, st = ctx.ds.splits["train"], ctx.cfg.classifier
    rng = np.random.default_rng([ctx.cfg.seed, 3])
    pos = np.flatnonzero(split.hand_label == 1)
    neg = np.flatnonzero(split.hand_label == 0)
    if not len(pos) or not len(neg):
        raise UserError(f"{ctx.ds.path}: the train split's hand labels hold {len(pos)} traversable and {len(neg)} untraversable frames; the classifier needs both classes")
    idx = np.sort(np.concatenate([rng.permutation(pos)[: st.n_positive], rng.permutation(neg)[: st.n_negative]]))
    return idx, split.hand_label[idx].astype(np.float32)


def head_config(ctx: Context, features: str) -> GONetConfig:
    m = ctx.cfg.model
    return GONetConfig(image_size=m.image_size, channels=ctx.ds.channels, width=m.width, latent=m.latent, features=features)


@torch.no_grad()
def predict(head: ClassifierHead, store: FeatureStore, idx: np.ndarray, device) -> np.ndarray:
    head.eval()
    out = [head(store.get(idx[s : s + 256], head.keys, device)).cpu() for s in range(0, len(idx), 256)]
    head.train()
    return torch.cat(out).numpy() if out else np.zeros(0, np.float32)


def fit_head(ctx: Context, features: str, store: FeatureStore, idx: np.ndarray, y: np.ndarray,
             val_store: FeatureStore, val_idx: np.ndarray, val_y: np.ndarray, *, epochs: int, patience: int,
             lr: float, batch_size: int, seed: int, weight_decay: float = 0.0, balance: bool = False,
             hazard: np.ndarray | None = None) -> tuple[ClassifierHead, dict]:
    """Train one classifier head with MSE and early stopping; returns the best head.

    ``balance`` weighs both classes equally in the loss (``balancing_weights``); with ``hazard``
    (what blocks each frame of ``idx``), each kind of obstacle too (``type_balancing_weights``).
    """
    torch.manual_seed(seed)
    head = ClassifierHead(head_config(ctx, features)).to(ctx.device)
    head_t = wrap(head, ctx.dist, ctx.device)
    opt = torch.optim.AdamW(head.parameters(), lr=lr, weight_decay=weight_decay)
    targets = torch.from_numpy(y).to(ctx.device)
    if balance and hazard is not None:
        weights = type_balancing_weights(targets, torch.from_numpy(np.asarray(hazard, np.int64)).to(ctx.device))
    else:
        weights = balancing_weights(targets) if balance else torch.ones_like(targets)
    best = {"val_loss": float("inf"), "epoch": -1, "state": None}
    for epoch in range(epochs):
        for _, local, global_size in epoch_batches(len(idx), batch_size, seed, epoch, 0, ctx.dist.rank, ctx.dist.world):
            p = head_t(store.get(idx[local], head.keys, ctx.device))
            # sum * world / global batch: DDP's gradient average is then the global batch's mean
            loss = (weights[local] * (p - targets[local]).pow(2)).sum() * ctx.dist.world / global_size
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        stop_if_requested(ctx.dist, f"classifier {features}: epoch {epoch}",
                          "the heads finished before it are saved")  # found by a helper: Ctrl-C ran on through every head
        val_loss = float(np.mean((predict(head, val_store, val_idx, ctx.device) - val_y) ** 2))
        if val_loss < best["val_loss"] - 1e-7:
            best = {"val_loss": val_loss, "epoch": epoch, "state": {k: v.detach().clone() for k, v in head.state_dict().items()}}
        elif epoch - best["epoch"] >= patience:
            break
    head.load_state_dict(best["state"])
    return unwrap(head_t).eval(), {"best_epoch": best["epoch"], "epochs_run": epoch + 1, "val_loss": best["val_loss"]}


def accuracy(p: np.ndarray, y: np.ndarray, threshold: float) -> float | None:
    """The share of frames called right at ``threshold`` (:func:`walkaid.metrics.called_traversable`)."""
    return metrics.accuracy(metrics.confusion_at(p, y, threshold))


def split_scores(p: np.ndarray, y: np.ndarray, threshold: float, split: str) -> dict[str, float | None]:
    """``{split}_accuracy`` and ``{split}_balanced`` (the mean of both classes' recalls: what a constant answer
    cannot game, 0.5 for either) at ``threshold``."""
    counts = metrics.confusion_at(p, y, threshold)
    return {f"{split}_accuracy": metrics.accuracy(counts), f"{split}_balanced": metrics.balanced_accuracy(counts)}


def train_classifier(ctx: Context) -> dict:
    """Every feature ablation (R, D, F, R+D, D+F, R+F, R+D+F); resumes per ablation."""
    resumed = ctx.resumable("classifier")
    if resumed is not None and resumed.get("complete"):
        return resumed["summary"]
    st = ctx.cfg.classifier
    stores = run_feature_stores(ctx)
    idx, y = labelled_train_set(ctx)
    hazard = train_hazards(ctx, idx) if st.balance_types and st.truth_labels else None
    (val_idx, val_y), (test_idx, test_y) = eval_frames(ctx.ds.splits["val"]), eval_frames(ctx.ds.splits["test"])
    if not len(val_idx):
        raise UserError(f"{ctx.ds.path}: the val split has no hand-labelled (or ground-truth) frames; early stopping needs them")
    results, heads = {}, {}
    for features in FEATURE_SETS:
        name = "classifier-" + features.replace("+", "")
        done = ctx.resumable(name)
        if done is not None:
            heads[features], results[features] = build_net(done["nets"]["classifier"]).to(ctx.device).eval(), done["summary"]
            continue
        head, info = fit_head(ctx, features, train_stores(ctx, stores), idx, y, stores["val"], val_idx, val_y, epochs=st.epochs,
                              patience=st.patience, lr=st.lr, batch_size=st.batch_size, seed=ctx.cfg.seed,
                              weight_decay=st.weight_decay, balance=st.truth_labels, hazard=hazard)
        results[features] = {
            **info,
            **split_scores(predict(head, stores["val"], val_idx, ctx.device), val_y, st.threshold, "val"),
            **split_scores(predict(head, stores["test"], test_idx, ctx.device), test_y, st.threshold, "test"),
        }
        heads[features] = head
        if ctx.dist.is_main:
            save_checkpoint(ctx.run.checkpoint(name), stage="classifier", nets={"classifier": ("classifier", head)},
                            **ctx.checkpoint_extra(step=0, epoch=info["epochs_run"], complete=True, summary=results[features]))
        barrier(ctx.dist)
    summary = {"train_frames": int(len(idx)), "train_positive": int(y.sum()), "truth_labels": st.truth_labels, "balance_types": hazard is not None,
               "augmented_copies": ctx.cfg.augment.feature_copies, "val_frames": int(len(val_idx)),
               "test_frames": int(len(test_idx)), "threshold": st.threshold, "ablations": results}
    write_report(ctx, summary)
    if ctx.dist.is_main:
        save_checkpoint(ctx.run.checkpoint("classifier"), stage="classifier", nets={"classifier": ("classifier", heads["R+D+F"])},
                        **ctx.checkpoint_extra(step=0, epoch=0, complete=True, summary=summary))
    barrier(ctx.dist)
    return summary


def write_report(ctx: Context, summary: dict) -> None:
    ctx.run.write_json("classifier.json", summary)
    pct = lambda v: "-" if v is None else f"{100 * v:.1f}%"  # noqa: E731
    labels = "truth- or hand-labelled (the classes weighed equally)" if summary["truth_labels"] else "hand-labelled"
    md = ["# GONet feature ablations", "",
          f"{summary['train_frames']} {labels} train frames ({summary['train_positive']} traversable), "
          f"counting {summary['augmented_copies']} augmented copies; val {summary['val_frames']}, test {summary['test_frames']} frames; threshold {summary['threshold']}.", "",
          "| features | val accuracy | test accuracy | val balanced | test balanced | best epoch | val MSE |",
          "|---|---|---|---|---|---|---|"]
    md += [f"| {k} | {pct(r['val_accuracy'])} | {pct(r['test_accuracy'])} | {pct(r.get('val_balanced'))} | "
           f"{pct(r.get('test_balanced'))} | {r['best_epoch']} | {r['val_loss']:.4f} |" for k, r in summary["ablations"].items()]
    md += ["", "A constant answer scores 50% balanced (its accuracy is the share of the class it names); the labels, 100%."]
    ctx.run.write_text("classifier.md", "\n".join(md) + "\n")


def load_classifier(ctx: Context) -> ClassifierHead:
    return build_net(ctx.completed("classifier")["nets"]["classifier"]).to(ctx.device).eval()
