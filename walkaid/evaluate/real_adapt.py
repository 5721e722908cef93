"""``walkaid evaluate real --adapt``: each unseen environment adapted on half of its free images.

What ``walkaid adapt`` does with a guided walk, done with an image environment: a fixed seeded
half of its free images are the positives (the caregiver's "the way was free here"), the rest of
the environment (the other free images and every blocked one) is scored before and after.

1. InvGen and Gen are fine-tuned on three quarters of the positives
   (:func:`walkaid.train.adapt.fine_tune`: positives only, the discriminator and the head frozen);
2. the operating point: the head's logit is shifted so that at most ``MAX_BLOCKED_FRACTION``
   of the held-out quarter of the positives is called blocked (the image analogue of the walk's
   false-alarm target: those images are free by the caregiver's word).

Two adapted decisions are scored: the GONet head (frozen, its logit shifted), and GONet's
residual alone as a one-class test (``|I - I'|`` of the fine-tuned generator, called blocked
above a threshold set the same way on the held-out positives): "the generator cannot reproduce
it" with the generator taught this place. The residual threshold is also set on the untuned
networks, to show what the fine-tuning itself adds.

No blocked image of the test environment is seen before it is scored.

How long to fine-tune is chosen per fold, never on a test environment: with several candidate
step counts, the fold's validation environment (which its GAN never sees; its labels choose
InvGen's lambda and stop the heads' training) is adapted the same way at each count (one run,
resumed from count to count), and the count whose tuned residual scores the best balanced
accuracy there is used for the fold's test environments (:func:`choose_steps`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from walkaid.train.adapt import AdaptSettings, fine_tune


# The image analogue of the walk's false-alarm target: at most this share of the held-out
# positives (free by the caregiver's word) may be called blocked.
MAX_BLOCKED_FRACTION = 0.1


def adapt_split(labels: np.ndarray, seed: int, env: str) -> np.ndarray:
    """bool mask of the environment's images adapted on: a seeded half of its free ones (at least one)."""
    free = np.flatnonzero(np.asarray(labels) == 1)
    rng = np.random.default_rng([seed, *env.encode()])
    chosen = rng.permutation(free)[: max(1, len(free) // 2)] if len(free) >= 2 else free[:0]
    mask = np.zeros(len(labels), bool)
    mask[chosen] = True
    return mask


@torch.no_grad()
def residual_energy(nets: dict[str, nn.Module], images: np.ndarray) -> np.ndarray:
    """Mean |I - I'| per image (uint8 (n, S, S, 3)), on the network's [-1, 1] scale."""
    from walkaid.evaluate.baselines import absolute_error
    from walkaid.train.api import to_float

    gen, invgen = nets["gen"].eval(), nets["invgen"].eval()
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2)
    out = [absolute_error(to_float(x[s : s + 128]), gen(invgen(to_float(x[s : s + 128])))) for s in range(0, len(x), 128)]
    return torch.cat(out).double().numpy() if out else np.zeros(0)


@torch.no_grad()
def gonet_logits(nets: dict[str, nn.Module], images: np.ndarray) -> np.ndarray:
    """The GONet head's logit per image (uint8 (n, S, S, 3)): extractor and head in eval mode."""
    from walkaid.nets import FeatureExtractor
    from walkaid.train.api import to_float

    extractor = FeatureExtractor(nets["gen"], nets["invgen"], nets["dis"]).eval()
    head = nets["head"].eval()
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2)
    out = []
    for s in range(0, len(x), 128):
        p = head(extractor(to_float(x[s : s + 128]))).double().clamp(1e-7, 1 - 1e-7)
        out.append(torch.log(p / (1 - p)))
    return torch.cat(out).numpy() if out else np.zeros(0)


def operating_offset(held_out_logits: np.ndarray, max_blocked_fraction: float) -> float:
    """The logit shift under which at most ``max_blocked_fraction`` of these free images are called blocked.

    Called free means p > 0.5 after the shift, i.e. logit + shift > 0; the shift puts the
    boundary just below the ``max_blocked_fraction`` quantile (0 without images).
    """
    logits = np.sort(np.asarray(held_out_logits, np.float64))
    if not len(logits):
        return 0.0
    allowed = min(int(np.floor(max_blocked_fraction * len(logits))), len(logits) - 1)  # images that may fall below
    return float(-logits[allowed] + 1e-6)


def adapt_environment(nets: dict[str, nn.Module], positives: np.ndarray, settings: AdaptSettings,
                      checkpoint: Path | None = None) -> tuple[dict, dict]:
    """Fine-tune on the positives (uint8 (n, S, S, 3)); returns (nets, summary).

    ``settings`` are those of ``walkaid adapt`` (its steps, batch, rate, lambda, held-out share
    and seed; lambda None = 0). The summary holds the head's ``logit_offset`` and the residual
    thresholds of the tuned and the untuned networks (``residual_threshold``,
    ``residual_threshold_untuned``), all set on the held-out positives. With ``checkpoint``, the
    fine-tuning resumes from it (and saves to it).
    """
    rng = np.random.default_rng(settings.seed)
    order = rng.permutation(len(positives))
    n_hold = max(1, int(round(len(order) * settings.holdout_fraction))) if len(order) >= 2 else 0
    hold, train = order[:n_hold], order[n_hold:]
    x_train = torch.from_numpy(np.ascontiguousarray(positives[np.sort(train)])).permute(0, 3, 1, 2).contiguous()
    tuned, info = fine_tune(nets, x_train, settings, settings.lam or 0.0, checkpoint=checkpoint, progress=False)
    held = positives[np.sort(hold)]
    frac = MAX_BLOCKED_FRACTION
    # free when the residual is below the threshold: the offset rule on -residual
    return tuned, {"train_images": int(len(train)), "held_out_images": int(n_hold),
                   "logit_offset": operating_offset(gonet_logits(tuned, held), frac),
                   "residual_threshold": operating_offset(-residual_energy(tuned, held), frac),
                   "residual_threshold_untuned": operating_offset(-residual_energy(nets, held), frac), "fine_tune": info}


def choose_steps(nets: dict[str, nn.Module], images: np.ndarray, labels: np.ndarray, env: str,
                 settings: AdaptSettings, candidates: list[int], checkpoint: Path) -> tuple[int, list[dict]]:
    """The step count (of ``candidates``) whose tuned residual scores best on a validation environment.

    The environment is adapted as a test environment would be (its :func:`adapt_split` half of
    free images) at each count in increasing order, the fine-tuning resumed from ``checkpoint``
    (so the counts cost one run of the largest), and scored on the rest by balanced accuracy.
    Ties go to fewer steps; without both classes to score, the smallest count is returned.
    """
    from walkaid.evaluate import metrics

    counts = sorted(set(candidates))
    learn = adapt_split(labels, settings.seed, env)
    scored_y = np.asarray(labels)[~learn]
    if not learn.any() or len(np.unique(scored_y)) < 2:
        return counts[0], []
    rows = []
    for steps in counts:
        tuned, summary = adapt_environment(nets, images[learn], replace(settings, steps=steps), checkpoint=checkpoint)
        p = metrics.anomaly_probability(residual_energy(tuned, images[~learn]), summary["residual_threshold"])
        rows.append({"steps": steps, "balanced_accuracy": metrics.balanced_accuracy(p, scored_y)})
    best = max(rows, key=lambda r: (r["balanced_accuracy"], -r["steps"]))
    return best["steps"], rows


__all__ = ["MAX_BLOCKED_FRACTION", "adapt_split", "adapt_environment", "choose_steps", "gonet_logits", "operating_offset",
           "residual_energy"]
