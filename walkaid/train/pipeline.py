"""The stages in order, the checks made before any of them starts, and the final outputs.

    gan -> invgen -> classifier -> reannotate -> temporal

Each stage skips itself when its checkpoint says it is complete, and continues from its
checkpoint when one is in progress, so `walkaid train all --resume RUN` picks up at the
stage (and step) where the run stopped. When the last stage is complete, RUN/summary.json,
RUN/summary.md and the combined checkpoints RUN/gonet.ckpt (gen, invgen, dis, classifier)
and RUN/gonet-t.ckpt (gen, invgen, dis, temporal) are written.
"""

from __future__ import annotations

import time

from walkaid.errors import UserError
from walkaid.train.run import Context

STAGES = ("gan", "invgen", "classifier", "reannotate", "temporal")


def stages_for(target: str) -> tuple[str, ...]:
    """`train all` runs every stage; `train temporal` includes its re-annotation."""
    if target == "all":
        return STAGES
    if target == "temporal":
        return ("reannotate", "temporal")
    return (target,)


def check_data(ctx: Context, stages: tuple[str, ...]) -> None:
    """Fail before any training when a stage that will run lacks the frames it needs."""
    train, val = ctx.ds.splits["train"], ctx.ds.splits["val"]
    if {"gan", "invgen"} & set(stages) and train.auto_positive.sum() < 2:
        raise UserError(f"{ctx.ds.path}: the train split has {int(train.auto_positive.sum())} auto_positive frames; the GAN needs traversable examples (check the annotation speed rule)")
    if "classifier" in stages:
        pos, neg = int((train.hand_label == 1).sum()), int((train.hand_label == 0).sum())
        if not pos or not neg:
            raise UserError(f"{ctx.ds.path}: the train split's hand labels hold {pos} traversable and {neg} untraversable frames; the classifier needs both classes")
        if not (val.hand_label >= 0).any() and not (val.truth >= 0).any():
            raise UserError(f"{ctx.ds.path}: the val split has no hand-labelled (or ground-truth) frames; early stopping needs them")


def run_stages(ctx: Context, target: str) -> dict:
    from walkaid.train.classifier import train_classifier
    from walkaid.train.gan import train_gan
    from walkaid.train.invgen import train_invgen
    from walkaid.train.reannotate import reannotate
    from walkaid.train.temporal import train_temporal

    runners = {"gan": train_gan, "invgen": train_invgen, "classifier": train_classifier,
               "reannotate": reannotate, "temporal": train_temporal}
    stages = stages_for(target)
    check_data(ctx, tuple(s for s in stages if not _complete(ctx, s)))  # a GAN taken or trained before needs no positives
    from walkaid.train.loop import stop_if_requested

    results = {}
    for stage in stages:
        stop_if_requested(ctx.dist, f"before {stage}", "the stages before it are saved")  # a stop in a stage that does not look
        started = time.monotonic()
        was_complete = _complete(ctx, stage)
        results[stage] = runners[stage](ctx)
        if not was_complete:
            wall = ctx.run.info.get("stage_wall_s", {})
            wall[stage] = round(wall.get(stage, 0.0) + time.monotonic() - started, 1)
            ctx.run.update_info(stage_wall_s=wall)
    write_final(ctx)
    return results


def _complete(ctx: Context, stage: str) -> bool:
    try:
        ctx.completed(stage)
        return True
    except UserError:
        return False


def _steps(payload: dict) -> int | None:
    """The steps a stage's nets trained: in this run, or where they were taken from (``--gan-from``; None: not recorded)."""
    return payload.get("taken_steps") if (payload.get("summary") or {}).get("taken_from") else payload.get("step")


def write_final(ctx: Context) -> None:
    """Combined checkpoints and the summary, once the stages they need are complete."""
    from walkaid.checkpoint import build_net, save_checkpoint

    if not ctx.dist.is_main or not all(_complete(ctx, s) for s in ("gan", "invgen", "classifier")):
        return
    nets = {**ctx.completed("gan")["nets"], **ctx.completed("invgen")["nets"]}
    frozen = {name: (name, build_net(nets[name])) for name in ("gen", "invgen", "dis")}
    steps = {stage: _steps(ctx.completed(stage)) for stage in ("gan", "invgen")}  # a combined file has no one step
    extra = ctx.checkpoint_extra(stage_steps=steps, complete=True)
    extra["invgen_lambda"] = ctx.completed("invgen").get("invgen_lambda")  # walkaid adapt fine-tunes with it
    classifier = build_net(ctx.completed("classifier")["nets"]["classifier"])
    save_checkpoint(ctx.run.path / "gonet.ckpt", stage="gonet", nets={**frozen, "classifier": ("classifier", classifier)}, **extra)
    if _complete(ctx, "temporal"):
        temporal = build_net(ctx.completed("temporal")["nets"]["temporal"])
        steps = {**steps, "temporal": _steps(ctx.completed("temporal"))}
        save_checkpoint(ctx.run.path / "gonet-t.ckpt", stage="gonet-t", nets={**frozen, "temporal": ("temporal", temporal)},
                        **{**extra, "stage_steps": steps})
        write_summary(ctx)


def _temporal_training(temporal: dict) -> str:
    members = temporal.get("member_heads") or []
    if not members:
        return f"{temporal['epochs']} epochs, best {temporal['best_epoch']}, stopped by {temporal['stopped_by']}"
    pct = lambda v: "-" if v is None else f"{100 * v:.1f}%"  # noqa: E731
    heads = "; ".join(f"seed {r['seed']}: best epoch {r['best_epoch']} of {r['epochs']}, val {pct(r['val_accuracy'])}, "
                      f"test {pct(r['test_accuracy'])}" for r in members)
    return f"{len(members)} heads merged into one (their mean logit); {heads}"


def _floors(ctx: Context) -> dict[str, dict[str, float | None]]:
    """Accuracy and balanced accuracy of always traversable, always blocked (floors) and the labels themselves
    (ceiling) on the frames the heads are scored on, by the heads' own definitions (found by a helper: a tiny
    run's GONet+T scored exactly the val split's share of traversable frames, and nothing said so)."""
    import numpy as np

    from walkaid.train.classifier import eval_frames, split_scores

    rows: dict[str, dict[str, float | None]] = {"always traversable (floor)": {}, "always blocked (floor)": {},
                                                "the labels (ceiling)": {}}
    for split in ("val", "test"):
        _, y = eval_frames(ctx.ds.splits[split])
        for name, p in zip(rows, (np.ones(len(y)), np.zeros(len(y)), np.asarray(y, np.float64))):
            scores = split_scores(p, y, ctx.cfg.classifier.threshold, split)
            rows[name].update({split: scores[f"{split}_accuracy"], f"{split}_balanced": scores[f"{split}_balanced"]})
    return rows


def write_summary(ctx: Context) -> None:
    from walkaid.train.inherit import taken_from

    gan = ctx.completed("gan")["summary"]
    invgen = ctx.completed("invgen")
    classifier = ctx.completed("classifier")["summary"]
    reann = ctx.completed("reannotate")["summary"]
    temporal = ctx.completed("temporal")["summary"]
    source = taken_from(invgen["summary"])  # InvGen (with the GAN) of another checkpoint: walkaid train all --gan-from
    sweep = [] if source else [ctx.completed(f"invgen-sweep{i}")["summary"] for i in range(len(ctx.cfg.invgen.lambdas))]
    variants = {f"GONet {k}": {"val": r["val_accuracy"], "test": r["test_accuracy"]} for k, r in classifier["ablations"].items()}
    variants["GONet R+D+F (re-annotated)"] = {"val": reann["retrained_val_accuracy"], "test": reann["retrained_test_accuracy"]}
    variants[temporal["variant"]] = {"val": temporal["val_accuracy"], "test": temporal["test_accuracy"]}
    # the same, balanced (a stage checkpoint from before session 33 has none: "-")
    balanced = {f"GONet {k}": {"val": r.get("val_balanced"), "test": r.get("test_balanced")} for k, r in classifier["ablations"].items()}
    balanced["GONet R+D+F (re-annotated)"] = {"val": reann.get("retrained_val_balanced"), "test": reann.get("retrained_test_balanced")}
    balanced[temporal["variant"]] = {"val": temporal.get("val_balanced"), "test": temporal.get("test_balanced")}
    floors = _floors(ctx)  # beside the variants, on the same frames: what a constant answer and the labels score
    info = ctx.run.info
    summary = {
        "dataset": info.get("dataset"), "data_fingerprint": ctx.ds.fingerprint, "data": info.get("data"),
        "model": ctx.cfg.model.model_dump() | {"channels": ctx.ds.channels},
        "accuracy": variants, "balanced_accuracy": balanced, "floors_and_ceiling": floors, "test_frames": temporal["test_frames"], "threshold": ctx.cfg.classifier.threshold,
        "epsilon": reann["epsilon"], "invgen_lambda": invgen["invgen_lambda"],
        "lambda_sweep": [{k: r.get(k) for k in ("lambda", "val_pixel_l1", "val_feature_l1", "auc_R", "auc_D", "score")} for r in sweep],
        "gan": gan, "temporal": temporal, "stage_wall_s": info.get("stage_wall_s", {}), "gan_from": source,
    }
    ctx.run.write_json("summary.json", summary)
    pct = lambda v: "-" if v is None else f"{100 * v:.1f}%"  # noqa: E731
    num = lambda v: "-" if v is None else f"{v:.4f}"  # noqa: E731
    md = ["# Training summary", "",
          f"dataset `{summary['dataset']}` (fingerprint `{ctx.ds.fingerprint[:16]}`), "
          f"model {ctx.cfg.model.image_size} px, w = {ctx.cfg.model.width}, latent {ctx.cfg.model.latent}, {ctx.ds.channels} channels.", "",
          f"## Accuracy (threshold {summary['threshold']}; test: {summary['test_frames']} labelled frames)", "",
          "| variant | val | test | val balanced | test balanced |", "|---|---|---|---|---|"]
    md += [f"| {k} | {pct(v['val'])} | {pct(v['test'])} | {pct(balanced[k]['val'])} | {pct(balanced[k]['test'])} |"
           for k, v in variants.items()]
    md += [f"| {k} | {pct(v['val'])} | {pct(v['test'])} | {pct(v['val_balanced'])} | {pct(v['test_balanced'])} |"
           for k, v in floors.items()]
    md += ["", "Balanced: the mean of the traversable and blocked recalls, which a constant answer cannot game; plain "
           "accuracy rewards naming the larger class (see the floors)."]
    md += ["", f"Re-annotation consistency epsilon = mean |P - P'| = {num(reann['epsilon'])} over "
           f"{reann['unlabelled_frames']} unlabelled train frames (the paper: 0.04).", "",
           f"## InvGen lambda sweep (chosen: {summary['invgen_lambda']})", ""]
    if source:
        md += [f"None in this run: the GAN and InvGen (lambda {summary['invgen_lambda']}) were taken from `{source}`."]
    else:
        md += ["| lambda | val pixel L1 | val feature L1 | AUC R | AUC D | score |", "|---|---|---|---|---|---|"]
        md += [f"| {r['lambda']} | {num(r['val_pixel_l1'])} | {num(r['val_feature_l1'])} | {num(r['auc_R'])} | {num(r['auc_D'])} | {num(r['score'])} |"
               for r in summary["lambda_sweep"]]
        md += ["| a constant residual (floor) | | | 0.5 | 0.5 | |", "| a perfect ranking (ceiling) | | | 1 | 1 | |", "",
               "AUC R / D: how often the residual of a blocked validation frame is above a traversable one's; below 0.5 "
               "it ranks them the wrong way round."]
    md += ["", "## Time per stage (wall seconds)", "", "| stage | s |", "|---|---|"]
    md += [f"| {k} | {v} |" for k, v in summary["stage_wall_s"].items()]
    trained = f"taken from `{taken_from(gan)}`" if taken_from(gan) else f"{gan['epochs']} epochs, {gan['steps']} steps, stopped by {gan['stopped_by']}"
    md += ["", f"GAN: {trained}; "
           f"{temporal['variant']}: {_temporal_training(temporal)}."]
    ctx.run.write_text("summary.md", "\n".join(md) + "\n")
