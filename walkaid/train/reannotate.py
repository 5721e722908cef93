"""Re-annotation (the paper's procedure for GONet+T's training targets).

GONet (R+D+F, from stage 3) labels every unlabelled train frame (neither auto_positive nor
hand labelled) with its probability P(i). A fresh GONet is then trained on the whole train
split with those targets (hand labels, 1 for automatic positives, P(i) for the rest), and

    epsilon = mean |P(i) - P'(i)| over the unlabelled frames

says how consistent the labelling is (the paper: 0.04). The per-frame targets are stored in
the checkpoint for GONet+T. Results: RUN/reannotate.json.
"""

from __future__ import annotations

import numpy as np
import torch

from walkaid.checkpoint import save_checkpoint
from walkaid.metrics import called_traversable
from walkaid.train.classifier import eval_frames, fit_head, load_classifier, predict, split_scores
from walkaid.train.distributed import barrier
from walkaid.train.features import run_feature_stores
from walkaid.train.run import Context


def train_targets(split, unlabelled: np.ndarray, p: np.ndarray) -> np.ndarray:
    """One target per train frame: the hand label, else 1 for automatic positives, else p."""
    y = np.where(split.auto_positive, 1.0, 0.0).astype(np.float32)
    y[unlabelled] = p
    hand = split.hand_label >= 0
    y[hand] = split.hand_label[hand]
    return y


def reannotate(ctx: Context) -> dict:
    resumed = ctx.resumable("reannotate")
    if resumed is not None and resumed.get("complete"):
        return resumed["summary"]
    st, threshold = ctx.cfg.reannotate, ctx.cfg.classifier.threshold
    stores = run_feature_stores(ctx)
    split = ctx.ds.splits["train"]
    unlabelled = split.unlabelled

    # (1) GONet labels the unlabelled frames
    p = predict(load_classifier(ctx), stores["train"], unlabelled, ctx.device)
    targets = train_targets(split, unlabelled, p)

    # (2) A fresh GONet learns from all train frames; epsilon compares the two on the unlabelled ones
    val_idx, val_y = eval_frames(ctx.ds.splits["val"])
    test_idx, test_y = eval_frames(ctx.ds.splits["test"])
    head, info = fit_head(ctx, "R+D+F", stores["train"], np.arange(len(split)), targets, stores["val"], val_idx, val_y,
                          epochs=st.epochs, patience=st.patience, lr=ctx.cfg.classifier.lr,
                          batch_size=ctx.cfg.classifier.batch_size, seed=ctx.cfg.seed + 4,
                          weight_decay=ctx.cfg.classifier.weight_decay)
    p_retrained = predict(head, stores["train"], unlabelled, ctx.device)
    summary = {
        "unlabelled_frames": int(len(unlabelled)),
        "epsilon": float(np.abs(p - p_retrained).mean()) if len(unlabelled) else None,
        "mean_probability": float(p.mean()) if len(unlabelled) else None,
        "labelled_traversable_fraction": float(called_traversable(p, threshold).mean()) if len(unlabelled) else None,
        **{f"retrained_{k}": v for k, v in split_scores(predict(head, stores["val"], val_idx, ctx.device), val_y, threshold, "val").items()},
        **{f"retrained_{k}": v for k, v in split_scores(predict(head, stores["test"], test_idx, ctx.device), test_y, threshold, "test").items()},
        **info,
    }
    ctx.run.write_json("reannotate.json", summary)
    if ctx.dist.is_main:
        save_checkpoint(ctx.run.checkpoint("reannotate"), stage="reannotate", nets={"classifier": ("classifier", head)},
                        **ctx.checkpoint_extra(step=0, epoch=info["epochs_run"], complete=True, summary=summary,
                                               targets=torch.from_numpy(targets)))
    barrier(ctx.dist)
    return summary
