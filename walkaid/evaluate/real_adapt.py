"""``walkaid evaluate real --adapt``: each unseen environment adapted on half of its free images.

What ``walkaid adapt`` does with a guided walk, done with an image environment: a fixed seeded
half of its free images are the positives (the caregiver's "the way was free here"), the rest of
the environment (the other free images and every blocked one) is scored before and after.

1. InvGen and Gen are fine-tuned on three quarters of the positives
   (:func:`walkaid.train.adapt.fine_tune`: positives only, the discriminator and the head frozen);
2. the operating point: the head's logit is shifted so that at most ``MAX_BLOCKED_FRACTION``
   of the held-out quarter of the positives is called blocked (the image analogue of the walk's
   false-alarm target: those images are free by the caregiver's word).

Two kinds of adapted decision are scored: the GONet head (frozen, its logit shifted), and
GONet's residual alone as a one-class test (``|I - I'|`` of the fine-tuned generator, called
blocked above a threshold set on the held-out positives): "the generator cannot reproduce it"
with the generator taught this place. The residual threshold is also set on the untuned
networks, to show what the fine-tuning itself adds.

The one-class test has :data:`RULES`, two reads of the residual map times three operating
points (:class:`OneClassRules`): R is the mean residual; Z standardises each pixel's residual
against the same pixel over the images fine-tuned on (as PaDiM does with features), so that a
rise where this place's free views never vary counts more than one where they always do. Which
rule an environment is scored by is chosen by the other test environments' labels, each scored
by its own fold, never by its own (:func:`choose_rules`): a choice among six is itself fitted,
and is scored as such. Z and the operating points were proposed after looking at the JetBot
environments (docs/results/README.md, "Real images").

No blocked image of the test environment is seen before it is scored. An environment with fewer
than ``MIN_FREE_TO_ADAPT`` free images is not adapted: it is scored as it is, every one-class rule
calling its images free.

How long to fine-tune is chosen per fold, never on a test environment: with several candidate
step counts, the fold's validation environment (which its GAN never sees; its labels choose
InvGen's lambda and stop the heads' training) is adapted the same way at each count (one run,
resumed from count to count), and the count whose tuned residual scores the best balanced
accuracy there is used for the fold's test environments (:func:`choose_steps`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from walkaid.train.adapt import AdaptSettings, fine_tune


# The image analogue of the walk's false-alarm target: at most this share of the held-out
# positives (free by the caregiver's word) may be called blocked.
MAX_BLOCKED_FRACTION = 0.1
MIN_FREE_TO_ADAPT = 4  # a half of them to adapt on: at least one to fine-tune on and one held out


def adapt_split(labels: np.ndarray, seed: int, env: str) -> np.ndarray:
    """bool mask of the environment's images adapted on: a seeded half of its free ones.

    Under :data:`MIN_FREE_TO_ADAPT` free images it is empty: adapting needs one image to fine-tune
    on and one held out to set the operating point.
    """
    free = np.flatnonzero(np.asarray(labels) == 1)
    rng = np.random.default_rng([seed, *env.encode()])
    chosen = rng.permutation(free)[: len(free) // 2] if len(free) >= MIN_FREE_TO_ADAPT else free[:0]
    mask = np.zeros(len(labels), bool)
    mask[chosen] = True
    return mask


@torch.no_grad()
def residual_maps(nets: dict[str, nn.Module], images: np.ndarray) -> np.ndarray:
    """|I - I'| per pixel, averaged over the colour channels: (n, S, S) float64 on the [-1, 1] scale."""
    from walkaid.train.api import to_float

    gen, invgen = nets["gen"].eval(), nets["invgen"].eval()
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2)
    out = []
    for s in range(0, len(x), 128):
        xf = to_float(x[s : s + 128])
        out.append((xf - gen(invgen(xf))).abs().mean(1))
    return torch.cat(out).double().numpy() if out else np.zeros((0, *images.shape[1:3]))


def residual_energy(nets: dict[str, nn.Module], images: np.ndarray) -> np.ndarray:
    """Mean |I - I'| per image (uint8 (n, S, S, 3)), on the network's [-1, 1] scale: the read R."""
    return residual_maps(nets, images).mean((1, 2))


# The one-class reads of the tuned residual map, and the operating points set on the held-out
# positives (free by the caregiver's word). RULES is every pair, the suite's own first: ties go to it.
READS = {
    "R": "mean |I - I'|",
    "Z": "mean of the per-pixel standardised residual (its positive part), against the images fine-tuned on",
}
POINTS = {
    "10%": f"at most {MAX_BLOCKED_FRACTION:.0%} of the held-out free images called blocked",
    "0%": "none of the held-out free images called blocked",
    "1.3x median": "1.3 x the held-out free images' median",
}
# With fewer than 10 held-out images "10%" may call none of them blocked, so it equals "0%".
RULE_PARTS = {f"{read} {point}": (read, point) for read in READS for point in POINTS}  # rule -> (read, point)
RULES = tuple(RULE_PARTS)
SUITE_RULE = RULES[0]  # "R 10%": the suite's one-class rule before the choice among RULES
Z_STD_FLOOR = 0.02  # added to the per-pixel spread, so that pixels that barely vary cannot dominate Z


def held_out_threshold(held_scores: np.ndarray, point: str) -> float:
    """The score above which an image is called blocked, set on held-out free images' scores."""
    held = np.asarray(held_scores, np.float64)
    if point == "1.3x median":
        return float(1.3 * np.median(held)) if len(held) else 0.0
    fraction = {"10%": MAX_BLOCKED_FRACTION, "0%": 0.0}[point]
    return operating_offset(-held, fraction)  # free when -score + t > 0: the offset rule on -score


@dataclass(frozen=True)
class OneClassRules:
    """Every rule of :data:`RULES`, fitted on one environment's adapted positives.

    Z's per-pixel mean and spread come from the residual maps of the images fine-tuned on; every
    threshold from the held-out quarter, which neither the fine-tuning nor Z's statistics saw.
    """

    mean_map: np.ndarray  # (S, S)
    std_map: np.ndarray  # (S, S)
    thresholds: dict[str, float]  # rule -> score above which an image is called blocked

    @classmethod
    def fit(cls, train_maps: np.ndarray, held_maps: np.ndarray) -> "OneClassRules":
        rules = cls(train_maps.mean(0), train_maps.std(0), {})
        held = rules.scores(held_maps)
        thresholds = {rule: held_out_threshold(held[read], point) for rule, (read, point) in RULE_PARTS.items()}
        return cls(rules.mean_map, rules.std_map, thresholds)

    def scores(self, maps: np.ndarray) -> dict[str, np.ndarray]:
        """read -> one score per map (high = unlike the free images adapted on)."""
        z = np.clip((maps - self.mean_map) / (self.std_map + Z_STD_FLOOR), 0.0, None)
        return {"R": maps.mean((1, 2)), "Z": z.mean((1, 2))}

    def probabilities(self, maps: np.ndarray) -> dict[str, np.ndarray]:
        """rule -> a traversable 'probability' per map that crosses 0.5 at the rule's threshold."""
        from walkaid.evaluate import metrics

        scores = self.scores(maps)
        return {rule: metrics.anomaly_probability(scores[RULE_PARTS[rule][0]], t) for rule, t in self.thresholds.items()}


def choose_rules(probabilities: dict[str, dict[str, np.ndarray]], labels: dict[str, np.ndarray]) -> dict[str, str]:
    """environment -> the rule it is scored by: the best pooled balanced accuracy over every other environment.

    ``probabilities`` maps environment -> rule -> p of its scored images, ``labels`` environment
    -> their labels. An environment's own labels never choose its rule; ties go to the earlier
    rule of :data:`RULES`, and an environment with no other to learn from gets the suite's own
    (the first).
    """
    from walkaid.evaluate import metrics

    chosen = {}
    for env in probabilities:
        others = [e for e in probabilities if e != env]
        if not others:
            chosen[env] = SUITE_RULE
            continue
        y = np.concatenate([labels[e] for e in others])

        def pooled(rule: str) -> float:
            return metrics.balanced_accuracy(np.concatenate([probabilities[e][rule] for e in others]), y) or 0.0

        chosen[env] = max(RULES, key=lambda rule: (pooled(rule), -RULES.index(rule)))
    return chosen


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

    Called free means p >= 0.5 after the shift (:func:`walkaid.metrics.called_traversable`), i.e.
    logit + shift >= 0; the shift puts the boundary just below the ``max_blocked_fraction``
    quantile (0 without images).
    """
    logits = np.sort(np.asarray(held_out_logits, np.float64))
    if not len(logits):
        return 0.0
    allowed = min(int(np.floor(max_blocked_fraction * len(logits))), len(logits) - 1)  # images that may fall below
    return float(-logits[allowed] + 1e-6)


def adapt_environment(nets: dict[str, nn.Module], positives: np.ndarray, settings: AdaptSettings,
                      checkpoint: Path | None = None) -> tuple[dict, dict, OneClassRules]:
    """Fine-tune on the positives (uint8 (n, S, S, 3)); returns (nets, summary, one-class rules).

    ``settings`` are those of ``walkaid adapt`` (its steps, batch, rate, lambda, held-out share
    and seed; lambda None = 0). The summary holds the head's ``logit_offset`` and the residual
    thresholds of the tuned and the untuned networks (``residual_threshold``,
    ``residual_threshold_untuned``: the suite's rule, R at 10%), all set on the held-out
    positives, and every rule's threshold (``rule_thresholds``). With ``checkpoint``, the
    fine-tuning resumes from it (and saves to it).
    """
    if len(positives) < 2:
        raise ValueError(f"adapting needs at least 2 free images (one to fine-tune on, one held out), got {len(positives)}")
    rng = np.random.default_rng(settings.seed)
    order = rng.permutation(len(positives))
    n_hold = max(1, int(round(len(order) * settings.holdout_fraction)))
    hold, train = order[:n_hold], order[n_hold:]
    x_train = torch.from_numpy(np.ascontiguousarray(positives[np.sort(train)])).permute(0, 3, 1, 2).contiguous()
    if settings.lam is None:
        settings = replace(settings, lam=0.0)
    tuned, info = fine_tune(nets, x_train, settings, checkpoint=checkpoint, progress=False)
    held = positives[np.sort(hold)]
    frac = MAX_BLOCKED_FRACTION
    rules = OneClassRules.fit(residual_maps(tuned, positives[np.sort(train)]), residual_maps(tuned, held))
    # free when the residual is below the threshold: the offset rule on -residual
    return tuned, {"train_images": int(len(train)), "held_out_images": int(n_hold),
                   "logit_offset": operating_offset(gonet_logits(tuned, held), frac),
                   "residual_threshold": rules.thresholds[SUITE_RULE],
                   "residual_threshold_untuned": operating_offset(-residual_energy(nets, held), frac),
                   "rule_thresholds": rules.thresholds, "fine_tune": info}, rules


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
        tuned, summary, _ = adapt_environment(nets, images[learn], replace(settings, steps=steps), checkpoint=checkpoint)
        p = metrics.anomaly_probability(residual_energy(tuned, images[~learn]), summary["residual_threshold"])
        rows.append({"steps": steps, "balanced_accuracy": metrics.balanced_accuracy(p, scored_y)})
    best = max(rows, key=lambda r: (r["balanced_accuracy"], -r["steps"]))
    return best["steps"], rows


__all__ = ["MAX_BLOCKED_FRACTION", "MIN_FREE_TO_ADAPT", "POINTS", "READS", "RULES", "RULE_PARTS", "SUITE_RULE",
           "OneClassRules", "adapt_environment", "adapt_split", "choose_rules", "choose_steps", "gonet_logits",
           "held_out_threshold", "operating_offset", "residual_energy", "residual_maps"]
