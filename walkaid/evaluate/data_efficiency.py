"""Suite ``data-efficiency`` (the paper's Table I): GONet's accuracy against the labelled-set size.

The feature extractor of a trained run (InvGen, Gen, Dis, frozen; the run's feature cache)
stays fixed; only the R+D+F classifier head is trained, with ``walkaid.train``'s own
``fit_head`` and settings, on n labelled train frames (n/2 traversable, n/2 not) for each n
of the paper (100 ... 2400), repeated with several seeds, and scored on the test split
(held-out buildings). Labels are the train split's hand labels; when a class has fewer than
n/2, simulator ground truth of other train frames tops it up (the hand labels of simulated
walks are themselves sampled from it), and the table says how many; when even that runs out,
the size is run with what exists and the table says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from walkaid.evaluate import metrics
from walkaid.evaluate.runs import fingerprints, labelled, open_run
from walkaid.evaluate.tables import Report, pyplot, save_figure


def labelled_pools(split) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per class: (hand-labelled train frames, other frames whose ground truth is that class)."""
    hand, truth = np.asarray(split.hand_label), np.asarray(split.truth)
    return {cls: (np.flatnonzero(hand == cls), np.flatnonzero((hand < 0) & (truth == cls))) for cls in (1, 0)}


def sample_labelled(pools: dict, per_class: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, dict]:
    """``per_class`` frames of each class, hand labels first; (indices, labels, counts)."""
    idx, y, counts = [], [], {}
    for cls, (hand, extra) in pools.items():
        from_hand = rng.permutation(hand)[:per_class]
        from_truth = rng.permutation(extra)[: max(0, per_class - len(from_hand))]
        chosen = np.concatenate([from_hand, from_truth])
        idx.append(chosen)
        y.append(np.full(len(chosen), float(cls), np.float32))
        counts[cls] = {"hand": int(len(from_hand)), "truth": int(len(from_truth))}
    order = np.argsort(np.concatenate(idx))
    return np.concatenate(idx)[order], np.concatenate(y)[order], counts


def run_data_efficiency(run: str | Path | None, data: str | Path | None, out: str | Path, *, command: str,
                        sizes: list[int], repeats: int = 3, seed: int = 0) -> Path:
    from walkaid.errors import UserError
    from walkaid.train.api import fit_head, predict, run_feature_stores

    if repeats < 1:
        raise UserError(f"--repeats must be at least 1, got {repeats}")
    ctx = open_run(run, data, need=("gan", "invgen"))
    (val_idx, val_y), (test_idx, test_y) = labelled(ctx, "val"), labelled(ctx, "test")
    if not len(val_idx) or not len(test_idx):
        raise UserError(f"{ctx.ds.path}: the val and test splits need labelled frames (hand labels or truth)")
    pools = labelled_pools(ctx.ds.splits["train"])
    available = {cls: len(h) + len(e) for cls, (h, e) in pools.items()}
    if not min(available.values()):
        raise UserError(f"{ctx.ds.path}: the train split has {available[1]} traversable and {available[0]} untraversable labelled frames; both are needed")
    stores = run_feature_stores(ctx)
    st = ctx.cfg.classifier

    report = Report("data-efficiency", out, command, "Table I: GONet accuracy against the number of labelled examples")
    report.seeds = {"sampling and head initialisation": [seed + r for r in range(repeats)]}
    report.fingerprints = fingerprints(ctx)
    table = report.table(
        "GONet (R+D+F) test accuracy", [
            ("requested", "labelled examples", ""), ("used", "used", ""), ("positive", "traversable", ""),
            ("negative", "untraversable", ""), ("from_truth", "of which from ground truth", ""),
            ("accuracy", "test accuracy (mean)", "pct"), ("std", "std", "pct"),
            ("balanced", "test balanced accuracy (mean)", "pct"), ("repeats", "repeats", "")],
        caption=f"Test split: {len(test_idx)} labelled frames of held-out buildings ({int(test_y.sum())} traversable); "
                f"threshold {st.threshold}; each size repeated {repeats}x with seeds {seed}..{seed + repeats - 1}.",
    )
    runs = []
    for n in sizes:
        accs, balanced, used = [], [], None
        for r in range(repeats):
            rng = np.random.default_rng([seed + r, n])
            idx, y, counts = sample_labelled(pools, n // 2, rng)
            head, info = fit_head(ctx, "R+D+F", stores["train"], idx, y, stores["val"], val_idx, val_y, epochs=st.epochs,
                                  patience=st.patience, lr=st.lr, batch_size=st.batch_size, seed=seed + r)
            p = predict(head, stores["test"], test_idx, ctx.device)
            accs.append(metrics.accuracy(p, test_y, st.threshold))
            balanced.append(metrics.balanced_accuracy(p, test_y, st.threshold))
            used = counts
            runs.append({"requested": n, "repeat": r, "seed": seed + r, "counts": counts, **info,
                         "test": metrics.scores(p, test_y, st.threshold)})
        positive, negative = used[1]["hand"] + used[1]["truth"], used[0]["hand"] + used[0]["truth"]
        table.rows.append({"requested": n, "used": positive + negative, "positive": positive, "negative": negative,
                           "from_truth": used[1]["truth"] + used[0]["truth"], "accuracy": float(np.mean(accs)),
                           "std": float(np.std(accs)), "balanced": float(np.mean(balanced)), "repeats": repeats})
        if positive + negative < n:
            report.note(f"{n} labelled examples requested, only {positive + negative} exist in the train split "
                        f"({positive} traversable, {negative} untraversable): that row uses them all.")
    references = report.table(
        "The floors and the ceiling on the same test frames",
        [("policy", "policy", ""), ("accuracy", "test accuracy", "pct"), ("balanced", "test balanced accuracy", "pct")],
        caption="A trivial policy needs no labels; the truth is what a perfect classifier scores.")
    for name, p in (("always traversable", np.ones(len(test_y))), ("always untraversable", np.zeros(len(test_y))),
                    ("the truth", np.asarray(test_y, np.float64))):
        references.rows.append({"policy": name, "accuracy": metrics.accuracy(p, test_y, st.threshold),
                                "balanced": metrics.balanced_accuracy(p, test_y, st.threshold)})
    report.data.update(runs=runs, available={"traversable": available[1], "untraversable": available[0]},
                       hand_labelled={"traversable": int(len(pools[1][0])), "untraversable": int(len(pools[0][0]))})
    if any(r["from_truth"] for r in table.rows):
        report.note("Where the hand labels ran short, simulator ground truth of other train frames topped the set up "
                    "(the dataset's hand labels are themselves sampled from that ground truth).")
    _plot(report, table.rows, references.rows)
    return report.write()


def _plot(report: Report, rows: list[dict], references: list[dict]) -> None:
    """Accuracy against labels, with each reference policy's accuracy (both constant answers, the truth) and
    the balanced accuracy every trivial policy gets."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.4))
    x = [r["used"] for r in rows]
    ax.errorbar(x, [r["accuracy"] for r in rows], yerr=[r["std"] for r in rows], marker="o", capsize=3, label="GONet R+D+F")
    ax.plot(x, [r["balanced"] for r in rows], marker="s", label="GONet R+D+F, balanced")
    for ref, style in zip(references, ("--", "-.", "-")):  # always traversable, always untraversable, the truth
        ax.axhline(ref["accuracy"], color="grey", ls=style, lw=1, label=f"{ref['policy']} (accuracy)")
    ax.axhline(0.5, color="grey", ls=":", lw=1, label="either constant answer (balanced)")
    ax.set_xscale("log")
    ax.set_xlabel("labelled training examples (half traversable)")
    ax.set_ylabel("test accuracy")
    ax.set_title("Data efficiency (Table I)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, report.figure_path("accuracy_vs_labels.png", "Test accuracy against the number of labelled examples."))
