"""walkaid evaluate real --test-data / --adapt: unseen environments, adapted on half their free images."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tests.evaluate.helpers import make_image_tree
from walkaid.cli import main
from walkaid.evaluate.real import ENV_REFERENCES
from walkaid.evaluate.real_adapt import (RULES, SUITE_RULE, Z_STD_FLOOR, OneClassRules, adapt_split, choose_rules,
                                         operating_offset)


def test_the_adapt_half_is_seeded_free_only_and_differs_per_environment():
    labels = np.array([1] * 20 + [0] * 30 + [1] * 11)
    a = adapt_split(labels, seed=0, env="envA")
    assert a.sum() == 15 and (labels[a] == 1).all()
    assert (a == adapt_split(labels, seed=0, env="envA")).all()
    assert not (a == adapt_split(labels, seed=0, env="envB")).all()
    assert adapt_split(np.array([1, 0, 0]), seed=0, env="e").sum() == 0  # one free image: nothing to spare
    assert adapt_split(np.array([1, 1, 1, 0]), seed=0, env="e").sum() == 0  # one to adapt on would leave none held out
    assert adapt_split(np.array([1, 1, 1, 1, 0]), seed=0, env="e").sum() == 2


def test_adapting_on_fewer_than_two_free_images_is_refused():
    from walkaid.evaluate.real_adapt import adapt_environment
    from walkaid.train.adapt import AdaptSettings

    with pytest.raises(ValueError, match="at least 2 free images"):
        adapt_environment({}, np.zeros((1, 8, 8, 3), np.uint8), AdaptSettings(steps=1))


@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.25, 0.5])
def test_the_operating_offset_calls_at_most_the_allowed_share_of_held_out_free_images_blocked(fraction):
    logits = np.random.default_rng(3).normal(-1.0, 2.0, 40)
    offset = operating_offset(logits, fraction)
    blocked = np.mean(logits + offset <= 0)
    assert blocked <= fraction
    assert np.mean(logits + offset - 2e-6 <= 0) > blocked  # and no smaller shift would do
    assert operating_offset(np.zeros(0), fraction) == 0.0


def test_one_class_rules_standardise_against_the_images_fine_tuned_on_and_threshold_on_the_held_out_ones():
    rng = np.random.default_rng(5)
    train = rng.gamma(2.0, 0.05, (30, 8, 8))
    held = rng.gamma(2.0, 0.05, (21, 8, 8))
    rules = OneClassRules.fit(train, held)
    assert set(rules.thresholds) == set(RULES)
    assert rules.scores(train.mean(0)[None])["Z"][0] == 0.0  # the mean free map is not unusual at all
    mean = train.mean(0)
    wide = np.where(np.arange(8)[:, None] + np.arange(8) == 10, mean + 20 * (train - mean), train)  # same mean, 20x the spread
    varied = OneClassRules.fit(wide, held)
    calm, restless = mean.copy(), mean.copy()
    calm[2, 3] += 0.5  # the same rise of |I - I'| where the free images vary little ...
    restless[5, 5] += 0.5  # ... and where they vary 20 times as much
    z_calm, z_restless = varied.scores(calm[None])["Z"][0], varied.scores(restless[None])["Z"][0]
    spread = wide.std(0)
    assert z_calm / z_restless == pytest.approx((spread[5, 5] + Z_STD_FLOOR) / (spread[2, 3] + Z_STD_FLOOR), rel=1e-6)
    assert z_calm > 5 * z_restless
    assert varied.scores(calm[None])["R"][0] == pytest.approx(varied.scores(restless[None])["R"][0])  # R cannot tell them apart
    p = rules.probabilities(held)
    for read in ("R", "Z"):
        assert np.mean(p[f"{read} 0%"] <= 0.5) == 0.0  # none of the held-out images called blocked
        assert 0.0 < np.mean(p[f"{read} 10%"] <= 0.5) <= 0.1
        median = np.median(rules.scores(held)[read])
        assert rules.thresholds[f"{read} 1.3x median"] == pytest.approx(1.3 * median)


def test_an_environments_rule_is_chosen_by_the_other_environments_labels_only():
    y = {"a": np.array([1] * 6 + [0] * 6), "b": np.array([1, 1, 1, 0, 0, 0]), "c": np.array([1, 1, 1, 0, 0, 0])}
    right = {e: np.where(labels == 1, 0.9, 0.1) for e, labels in y.items()}
    probs = {e: {r: np.full(len(labels), 0.9) for r in RULES} for e, labels in y.items()}  # every rule says "free" ...
    for e in ("b", "c"):
        probs[e]["Z 0%"] = right[e]  # ... except Z 0%, right on b and c
    probs["a"]["Z 0%"] = 1 - right["a"]  # and wrong on a,
    probs["a"]["R 0%"] = right["a"]  # where R 0% is right: a's own labels, or all three pooled, would choose R 0%
    # b and c choose Z 0% for a; a and c choose R 0% for b (pooled 83% against Z 0%'s 33%), a and b for c
    assert choose_rules(probs, y) == {"a": "Z 0%", "b": "R 0%", "c": "R 0%"}
    probs["a"]["R 0%"] = probs["a"]["R 10%"]  # R 0% no better than the rest on a: for b, the first of the tied rules
    assert choose_rules(probs, y)["b"] == "R 10%"
    assert choose_rules({"a": probs["a"]}, {"a": y["a"]}) == {"a": SUITE_RULE}  # alone: the suite's rule


def test_trained_on_one_tree_tested_on_another_with_adaptation(tmp_path):
    train = make_image_tree(tmp_path / "train", {"envA": (8, 6), "envB": (6, 8), "envC": (10, 10)})
    test = make_image_tree(tmp_path / "test", {"envX": (10, 6), "envY": (7, 9)}, seed=1)
    out = tmp_path / "real"
    argv = ["evaluate", "real", "--data", str(train), "--test-data", str(test), "--adapt", "--steps", "2,1",
            "--gan-steps", "6", "--out", str(out)]
    assert main(argv) == 0
    data = json.loads((out / "results.json").read_text())
    (fold,) = data["folds"]
    assert fold["test"] == ["envX", "envY"] and fold["val"] == ["envC"] and set(fold["train"]) == {"envA", "envB"}
    # the step count is chosen on the validation environment, each candidate scored there
    tried = fold["adapt_steps_validation"]
    assert [r["steps"] for r in tried] == [1, 2] and all(0.0 <= r["balanced_accuracy"] <= 1.0 for r in tried)
    best = max(r["balanced_accuracy"] for r in tried)
    assert fold["adapt_steps"] == min(r["steps"] for r in tried if r["balanced_accuracy"] == best)
    assert all(data["per_environment"][e]["adaptation"]["fine_tune"]["steps"] == fold["adapt_steps"] for e in ("envX", "envY"))
    keys = {"balanced_accuracy", "free_recall", "blocked_recall", "roc_auc"}
    for decision in ("before", "after", "after_head", "after_residual", "untuned_residual"):
        assert keys <= set(data["pooled"][decision])
    for rule in RULES:
        assert keys <= set(data["pooled"]["rules"][rule])
    for env, other in (("envX", "envY"), ("envY", "envX")):  # the headline: the rule the other environment's labels chose
        e = data["per_environment"][env]
        on_other = {r: data["per_environment"][other]["rules"][r]["balanced_accuracy"] or 0.0 for r in RULES}
        assert e["chosen_rule"] == next(r for r in RULES if on_other[r] == max(on_other.values()))
        assert e["after"] == e["rules"][e["chosen_rule"]]
        assert e["after_residual"] == e["rules"][SUITE_RULE]  # the suite's rule before the choice, still reported
    for env, (free, blocked) in {"envX": (10, 6), "envY": (7, 9)}.items():
        e = data["per_environment"][env]
        assert e["adaptation"]["adapt_images"] == free // 2
        assert e["before"]["images"] == e["after"]["images"] == free - free // 2 + blocked  # scored: the rest
        assert e["adaptation"]["train_images"] + e["adaptation"]["held_out_images"] == free // 2
    assert data["pooled"]["always free (floor)"]["balanced_accuracy"] == 0.5
    assert data["pooled"]["the labels (ceiling)"]["balanced_accuracy"] == 1.0
    assert "--test-data" in data["command"] and "--adapt" in data["command"]
    assert "after adapting" in (out / "results.md").read_text()
    assert (out / "results.md").read_text().count(ENV_REFERENCES) == 2  # the per-environment tables name their floors


def test_an_environment_with_too_few_free_images_to_adapt_on_is_scored_as_it_is(tmp_path):
    train = make_image_tree(tmp_path / "train", {"envA": (8, 6), "envB": (6, 8), "envC": (10, 10)})
    test = make_image_tree(tmp_path / "test", {"envX": (10, 6), "envZ": (3, 5)}, seed=1)
    out = tmp_path / "real"
    assert main(["evaluate", "real", "--data", str(train), "--test-data", str(test), "--adapt", "--steps", "1",
                 "--gan-steps", "6", "--out", str(out)]) == 0
    data = json.loads((out / "results.json").read_text())
    z, x = data["per_environment"]["envZ"], data["per_environment"]["envX"]
    assert z["adaptation"]["adapt_images"] == 0 and z["adaptation"]["rule_thresholds"] == {}
    assert z["before"]["images"] == 8  # nothing spent on adapting: every image scored
    for rule in RULES:  # no held-out free image to set a threshold: called free, not blocked
        assert (z["rules"][rule]["free_recall"], z["rules"][rule]["blocked_recall"]) == (1.0, 0.0)
    assert x["adaptation"]["adapt_images"] == 5 and set(x["adaptation"]["rule_thresholds"]) == set(RULES)


def test_choosing_the_steps_resumes_one_run_and_equals_separate_runs(tmp_path):
    """Each candidate count is scored on the fine-tuning it would get alone (the run resumed from count to count)."""
    from walkaid.evaluate.real_adapt import adapt_environment, choose_steps
    from walkaid.nets import Dis, Gen, InvGen
    from walkaid.train.adapt import AdaptSettings
    from walkaid.nets.gonet import ClassifierHead, GONetConfig

    cfg = GONetConfig(image_size=32, width=4, latent=8)
    torch.manual_seed(0)
    nets = {"gen": Gen(cfg.gan), "invgen": InvGen(cfg.gan), "dis": Dis(cfg.gan), "head": ClassifierHead(cfg)}
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (24, 32, 32, 3), dtype=np.uint8)
    labels = np.array([1] * 14 + [0] * 10)
    settings = AdaptSettings(steps=1, batch_size=4)
    chosen, rows = choose_steps(nets, images, labels, "envV", settings, [3, 1], tmp_path / "val.pt")
    assert [r["steps"] for r in rows] == [1, 3] and chosen in (1, 3)
    learn = adapt_split(labels, 0, "envV")
    alone, _, _ = adapt_environment(nets, images[learn], AdaptSettings(steps=3, batch_size=4))
    resumed, _, _ = adapt_environment(nets, images[learn], AdaptSettings(steps=3, batch_size=4), checkpoint=tmp_path / "val.pt")
    for a, b in zip(alone["gen"].state_dict().values(), resumed["gen"].state_dict().values()):
        assert torch.equal(a, b)


def test_a_test_tree_that_overlaps_the_training_tree_is_refused(tmp_path, capsys):
    tree = make_image_tree(tmp_path / "tree", {"envA": (6, 6), "envB": (6, 6)})
    assert main(["evaluate", "real", "--data", str(tree), "--test-data", str(tree), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unseen" in err[0]
    assert not (tmp_path / "o").exists()
