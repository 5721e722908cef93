"""Suite ``real``: the semi-supervised recipe on real camera images, tested on unseen environments.

Input: an image-folder tree ``SRC/<env>/{free,blocked}/*.jpg`` (each folder one environment,
e.g. JetBot collision-avoidance sets). Environments are dealt into k folds; in fold i the
environments of fold i are the test set, one other environment is the validation set (early
stopping, the autoencoder's threshold) and the rest train. So every environment is tested
once, by models that never saw it.

Per fold, on the same training images:
- **GONet** (the recipe): ``walkaid.train``'s GAN on the train environments' free images,
  InvGen, then the classifier heads (every feature set) on the train environments' labels;
- **supervised CNN**: the discriminator's architecture trained from scratch on the same labels;
- **autoencoder**: InvGen + Gen trained from scratch (L2) on the free images, its
  reconstruction error thresholded on the validation environment (balanced accuracy).

Environments are very imbalanced, so the headline is balanced accuracy (mean of the free and
blocked recalls), with per-class recall per environment. Training is a fixed number of steps
(``gan_steps`` per fold, the other stages in proportion; the baselines stop by patience on the
validation environment), so a rerun of the same command gives the same figures;
``minutes`` adds an optional time box, shared by the folds.

With ``--work``, a rerun reuses a fold's trained GONet (GAN, InvGen, heads) when the fold's
dataset, its training config and the code that trains it are exactly those it was trained with,
and resumes it where a stop left it; anything else in the fold is made again. So a run that was
stopped resumes, and a change to what is scored after training (the adaptation, the one-class
rules) costs no training.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from walkaid.errors import UserError, require_folder
from walkaid.evaluate import metrics
from walkaid.evaluate.tables import Report, bar_chart
from walkaid.nets import FEATURE_SETS, GanConfig
from walkaid.outdir import check_writable_dir, is_empty_or_missing
from walkaid.train.config import WIDTH_RANGE

METHODS = ("GONet", "supervised CNN", "autoencoder")
WORK_MARKER = ".walkaid-real-work"  # marks a --work folder as this suite's, whose folds a rerun reuses or replaces
# The floors and the ceiling, scored beside every method: p from the labels y (1 free, 0 blocked).
REFERENCES = {"always free (floor)": np.ones_like, "always blocked (floor)": np.zeros_like, "the labels (ceiling)": lambda y: y}
ENV_REFERENCES = ("Beside every row: in an environment of both classes, always free and always blocked (the floors) "
                  "score 50.0% balanced and AUC 0.5, the labels (the ceiling) 100% and 1.")


# --------------------------------------------------------------------------- data


def read_environments(src: Path, size: int, work: Path, seed: int, name: str = "imported") -> tuple[dict[str, dict[str, np.ndarray]], str]:
    """Every environment's images (uint8 (n, S, S, 3) RGB) and labels (1 free / 0 blocked).

    The images are read and resized by ``walkaid.data.importers.import_folders`` (into a scratch
    dataset under ``work``), so they are exactly what ``walkaid dataset import`` would give.
    Returns the environments and the imported dataset's fingerprint.
    """
    from walkaid.data.dataset import SPLITS, load_dataset
    from walkaid.data.importers import import_folders

    require_folder(src, "<env>/free/*.jpg and <env>/blocked/*.jpg")
    require_both_classes(src)
    imported = work / name
    if imported.exists():
        shutil.rmtree(imported)
    import_folders(src, imported, size=size, seed=seed, progress=False, split="train")  # pooled below: the split is not used
    ds = load_dataset(imported)
    names = [w["name"] for w in ds.meta["walks"]]
    envs: dict[str, dict[str, np.ndarray]] = {}
    for split in SPLITS:
        s = ds.splits[split]
        for w in np.unique(s.walk):
            rows = np.flatnonzero(np.asarray(s.walk) == w)
            envs[names[int(w)]] = {"images": np.asarray(s.images[rows]), "labels": np.asarray(s.hand_label[rows]).astype(np.int8)}
    return dict(sorted(envs.items())), ds.fingerprint


def require_both_classes(src: Path) -> None:
    """Every environment of ``src`` holds free/ and blocked/ images (each is scored on both, and trains the
    classifier of the folds that do not test it); one line naming the first that does not, before any import.
    A folder of ``src`` with neither (``Free/``, ``traversable/``, nothing) is named too: the import would drop
    it without a word, and the figures would stand for fewer environments than the caregiver gave."""
    from walkaid.data.importers import environment_classes

    layout = "<environment>/free/*.jpg and <environment>/blocked/*.jpg"
    classes = environment_classes(src)
    folders = list(classes)
    for env, has in classes.items():
        if any(has.values()) and not all(has.values()):
            missing = next(cls for cls, found in has.items() if not found)
            raise UserError(f"{env}: no {missing}/ images (every environment is scored on free and blocked images and trains "
                            f"the folds that do not test it: give it both, or move it out of {src})")
    neither = [env for env, has in classes.items() if not any(has.values())]
    if neither and len(neither) == len(folders):
        raise UserError(f"{src}: none of its {len(folders)} folders ({', '.join(p.name for p in folders[:4])}"
                        f"{', ...' if len(folders) > 4 else ''}) holds free/ and blocked/ images; the layout is {layout}")
    if neither:
        held = sorted(p.name + ("/" if p.is_dir() else "") for p in neither[0].iterdir())[:4]
        raise UserError(f"{neither[0]}: neither free/ nor blocked/ images ({'it holds ' + ', '.join(held) if held else 'empty'}; "
                        f"the layout is {layout}, named in lower case): fix it, or move it out of {src}")


def make_folds(envs: dict[str, dict], k: int, seed: int) -> list[dict[str, list[str]]]:
    """k folds: test = every k-th environment of a seeded order; val = one other environment.

    The validation environment of fold i is the first environment of fold i+1 that has at
    least 10 images of each class (else the first one of fold i+1).
    """
    names = sorted(envs)
    if len(names) < 3:
        raise UserError(f"{len(names)} environment(s) found; leave-environments-out needs at least 3 (train, val, test)")
    # every fold needs a test, a validation and a training environment; the first fold tests ceil(n / k)
    allowed = [j for j in range(2, len(names) + 1) if len(names) - math.ceil(len(names) / j) - 1 >= 1]
    if k not in allowed:
        raise UserError(f"--folds must be between {allowed[0]} and {allowed[-1]} for {len(names)} environments "
                        f"(every fold needs a test, a validation and a training environment), got {k}")
    order = [names[i] for i in np.random.default_rng(seed).permutation(len(names))]
    chunks = [order[i::k] for i in range(k)]
    folds = []
    for i, test in enumerate(chunks):
        nxt = chunks[(i + 1) % k]
        balanced = [e for e in nxt if min((envs[e]["labels"] == 1).sum(), (envs[e]["labels"] == 0).sum()) >= 10]
        val = (balanced or nxt)[:1]
        train = [e for e in order if e not in test and e not in val]
        folds.append({"test": sorted(test), "val": val, "train": sorted(train)})
    return folds


def write_fold_dataset(out: Path, envs: dict[str, dict], fold: dict[str, list[str]]) -> Path:
    """A dataset folder (docs/architecture.md "Dataset") for one fold.

    Train free images are the GAN's automatic positives; every image is hand labelled
    (there are no unlabelled frames, so no re-annotation and no temporal stage).
    """
    from walkaid.data.dataset import fingerprint

    names = sorted(envs)
    size = next(iter(envs.values()))["images"].shape[1]
    counts, walks = {}, []
    for split in ("train", "val", "test"):
        parts = fold[split]
        labels = np.concatenate([envs[e]["labels"] for e in parts])
        arrays = {
            "images": np.concatenate([envs[e]["images"] for e in parts]),
            "auto_positive": (labels == 1) if split == "train" else np.zeros(len(labels), bool),
            "hand_label": labels.astype(np.int8),
            "truth": np.full(len(labels), -1, np.int8),
            "walk": np.concatenate([np.full(len(envs[e]["labels"]), names.index(e), np.int32) for e in parts]),
            "frame": np.concatenate([np.arange(len(envs[e]["labels"]), dtype=np.int32) for e in parts]),
            "t_s": np.full(len(labels), np.nan, np.float32),
        }
        (out / split).mkdir(parents=True, exist_ok=True)
        for key, value in arrays.items():
            np.save(out / split / f"{key}.npy", value)
        counts[split] = {"frames": int(len(labels)), "auto_positive": int(arrays["auto_positive"].sum()),
                         "hand_positive": int((labels == 1).sum()), "hand_negative": int((labels == 0).sum())}
    for e in names:
        split = next((s for s in ("train", "val", "test") if e in fold[s]), "unused")
        walks.append({"path": e, "name": e, "building": e, "frames": int(len(envs[e]["labels"])), "split": split, "timed": False})
    meta = {"format": "walkaid-dataset/1", "image_size": int(size), "channels": 3, "layout": "mono", "depth": False,
            "fingerprint": fingerprint(out), "splits": counts, "buildings": fold, "walks": walks,
            "annotation": {"rule": "free = hand 1, blocked = hand 0; train free images are also auto_positive",
                           "split_by": "environment (walkaid evaluate real fold)"}}
    (out / "dataset.json").write_text(json.dumps(meta, indent=2) + "\n")
    return out


# --------------------------------------------------------------------------- training per fold


# Each fold's training budget, as shares of the GAN's steps: InvGen's full run and each lambda of its sweep.
INVGEN_SHARE, SWEEP_SHARE = 0.25, 0.05
BATCH_SIZE = 32
LATENT = 32  # the GAN's latent size in this suite


def train_config(image_size: int, width: int, seed: int, positives: int, *, gan_steps: int, fold_minutes: float | None = None):
    """The training config of one fold: small model, every long stage a fixed number of steps.

    The GAN trains for ``gan_steps`` optimizer steps (rounded up to whole epochs over the fold's
    ``positives``), InvGen for ``INVGEN_SHARE`` of them after a sweep of ``SWEEP_SHARE`` each, so
    the same command gives the same networks however busy the cores are (another kind of CPU
    may round differently). ``fold_minutes`` adds a time box on top (None: none): stages that
    reach it stop early, and the folds table says so.
    """
    from walkaid.train.api import TrainConfig
    from walkaid.train.loop import batches_per_epoch

    per_epoch = max(1, batches_per_epoch(positives, BATCH_SIZE))
    epochs = lambda steps: max(1, math.ceil(steps / per_epoch))  # noqa: E731
    box = lambda share: None if fold_minutes is None else share * fold_minutes  # noqa: E731
    return TrainConfig.model_validate({
        "seed": seed,
        "model": {"image_size": image_size, "width": width, "latent": LATENT},
        "gan": {"epochs": epochs(gan_steps), "batch_size": BATCH_SIZE, "max_minutes": box(0.45), "grid_size": 16},
        "invgen": {"lambdas": [0.0, 0.3], "sweep_epochs": epochs(SWEEP_SHARE * gan_steps), "sweep_max_minutes": box(0.04),
                   "epochs": epochs(INVGEN_SHARE * gan_steps), "max_minutes": box(0.12), "batch_size": BATCH_SIZE, "lr": 1e-3,
                   "val_frames": 256},
        "classifier": {"n_positive": 100000, "n_negative": 100000, "epochs": 300, "patience": 30, "batch_size": 64},
        "checkpoint": {"every_steps": 100000, "every_minutes": 1000.0},
    })


def gonet_fold(run_dir: Path, data_dir: Path, cfg) -> tuple[dict[str, np.ndarray], dict, dict]:
    """Train GAN, InvGen and the GONet heads with walkaid.train.

    Returns the test-set probabilities per feature set, a summary, and the trained networks
    (gen, invgen, dis and the R+D+F head, for adaptation).
    """
    from walkaid.train.api import Context, Run, load_gan, load_invgen, open_dataset, predict, run_feature_stores, run_stages
    from walkaid.checkpoint import build_net

    ds = open_dataset(data_dir)
    reused = reusable_run(run_dir, ds.fingerprint, cfg)
    if not reused:
        remove(run_dir)
        Run.create(run_dir, cfg, ds, "cpu").update_info(training_code=training_code())
    run = Run.open(run_dir)[0]
    ctx = Context(run, cfg, ds, torch.device("cpu"), progress=False)
    info = {}
    for stage in ("gan", "invgen", "classifier"):
        info[stage] = run_stages(ctx, stage)[stage]
    stores = run_feature_stores(ctx)
    test_idx = np.arange(len(ds.splits["test"]))
    p = {}
    for features in FEATURE_SETS:
        head = build_net(ctx.completed("classifier-" + features.replace("+", ""))["nets"]["classifier"]).eval()
        p[features] = predict(head, stores["test"], test_idx, ctx.device)
    summary = {"gan": {k: info["gan"][k] for k in ("positives", "epochs", "steps", "elapsed_s", "stopped_by")},
               "invgen": {k: info["invgen"].get(k) for k in ("lambda", "epochs", "steps", "elapsed_s", "stopped_by")},
               "classifier_train_frames": info["classifier"]["train_frames"], "reused": reused}
    gen, dis = load_gan(ctx)
    nets = {"gen": gen, "invgen": load_invgen(ctx), "dis": dis,
            "head": build_net(ctx.completed("classifier-RDF")["nets"]["classifier"]).eval()}
    return p, summary, nets


# What trains a fold, beside its dataset and config: a run made by other code is not reused.
TRAINING_CODE = ("walkaid/checkpoint.py", "walkaid/nets", "walkaid/train")
NOT_TRAINING = ("adapt.py", "adapt_commands.py", "commands.py", "oneshot.py")  # in walkaid/train, run after training


def training_code() -> str:
    """A hash of the source files that train a fold (and of torch's version)."""
    from walkaid.evaluate.runs import code_hash

    return code_hash(TRAINING_CODE, skip=NOT_TRAINING)


def reusable_run(run_dir: Path, data_fingerprint: str, cfg) -> bool:
    """Whether a fold's earlier training run was made from this very dataset, config and training code."""
    from walkaid.train.config import config_yaml

    try:
        info = json.loads((run_dir / "run.json").read_text())
        return (isinstance(info, dict) and info.get("data_fingerprint") == data_fingerprint
                and info.get("training_code") == training_code() and (run_dir / "config.yaml").read_text() == config_yaml(cfg))
    except (OSError, ValueError):
        return False


def remove(path: Path) -> None:
    """Delete a file, a link or a folder tree, if it is there."""
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.exists():
        shutil.rmtree(path)


def prepare_fold_dir(fold_dir: Path) -> None:
    """Empty a fold's folder for a new run, all but its training run, which :func:`gonet_fold` reuses if it matches."""
    if fold_dir.exists():
        for child in fold_dir.iterdir():
            if child.name != "run":
                remove(child)


def baseline_fold(envs: dict, fold: dict, image_size: int, width: int, fold_minutes: float | None, seed: int) -> tuple[dict, dict]:
    """The supervised CNN and the autoencoder on the fold's data; test probabilities (and thresholds)."""
    from walkaid.evaluate.baselines import absolute_error, batched, train_autoencoder, train_cnn

    def stack(split):
        x = np.concatenate([envs[e]["images"] for e in fold[split]])
        y = np.concatenate([envs[e]["labels"] for e in fold[split]]).astype(np.float32)
        return torch.from_numpy(x).permute(0, 3, 1, 2).contiguous(), y

    (x_tr, y_tr), (x_va, y_va), (x_te, y_te) = stack("train"), stack("val"), stack("test")
    cfg = GanConfig(image_size, 3, width, 32)
    max_s = None if fold_minutes is None else 60 * 0.12 * fold_minutes
    cnn, cnn_info = train_cnn(cfg, x_tr, y_tr, x_va, y_va, seed=seed, epochs=300, batch_size=32, patience=15,
                              max_s=max_s)
    ae, ae_info = train_autoencoder(cfg, x_tr[y_tr > 0.5], x_va[y_va > 0.5], seed=seed, epochs=300, batch_size=32,
                                    lr=1e-3, patience=15, max_s=max_s)
    error = lambda x: absolute_error(x, ae(x))  # noqa: E731
    val_error, test_error = batched(error, x_va), batched(error, x_te)
    # predicted traversable when error <= t, i.e. -error > -t
    threshold = -metrics.choose_threshold(-val_error, y_va, "balanced_accuracy")
    p = {"supervised CNN": batched(cnn, x_te), "autoencoder": metrics.anomaly_probability(test_error, threshold)}
    return p, {"supervised CNN": cnn_info, "autoencoder": {**ae_info, "threshold": threshold}}


# --------------------------------------------------------------------------- the suite


def run_real(src: str | Path, out: str | Path, *, command: str, folds: int = 3, image_size: int = 32, width: int = 16,
             gan_steps: int = 4000, minutes: float | None = None, seed: int = 0, work: str | Path | None = None, test_src: str | Path | None = None,
             adapt: bool = False, adapt_steps: int | list[int] = 400) -> Path:
    """Train per fold, score every environment by a model that never saw it (and, with ``adapt``, after adapting to it).

    With ``test_src``, one fold: every environment of ``src`` trains (one of them validates) and
    every environment of ``test_src`` is tested. ``adapt_steps``: the fine-tuning steps, or several
    candidates, one of which each fold chooses on its validation environment.
    """
    src, out = Path(src), Path(out)
    if not 32 <= image_size <= 512 or image_size % 16:
        raise UserError(f"--image-size must be a multiple of 16 from 32 to 512, got {image_size}")
    if not WIDTH_RANGE[0] <= width <= WIDTH_RANGE[1]:
        raise UserError(f"--width must be {WIDTH_RANGE[0]} to {WIDTH_RANGE[1]}, got {width}")
    if gan_steps < 1:
        raise UserError(f"--gan-steps must be at least 1, got {gan_steps}")
    if minutes is not None and minutes <= 0:
        raise UserError(f"--minutes must be positive, got {minutes}")
    adapt_steps = sorted(set([adapt_steps] if isinstance(adapt_steps, int) else adapt_steps))
    if not adapt_steps or adapt_steps[0] < 1:
        raise UserError(f"--steps must be one or more step counts of at least 1, got {adapt_steps}")
    scratch = Path(work) if work else Path(tempfile.mkdtemp(prefix="walkaid-real-"))
    marker = scratch / WORK_MARKER  # its folders are rewritten on every run: only in a folder walkaid made
    check_writable_dir(scratch, flag="--work")
    if work and not is_empty_or_missing(scratch) and not marker.is_file():
        raise UserError(f"--work {scratch}: not empty, and not marked as this suite's (each run rewrites the folds "
                        f"there; a folder from before walkaid marked them has no {WORK_MARKER}): give a new or empty folder")
    scratch.mkdir(parents=True, exist_ok=True)
    marker.touch()
    try:
        return _run(src, out, scratch, command=command, k=folds, size=image_size, width=width, gan_steps=gan_steps, minutes=minutes, seed=seed,
                    test_src=Path(test_src) if test_src else None, adapt=adapt, adapt_steps=adapt_steps)
    finally:
        if not work:
            shutil.rmtree(scratch, ignore_errors=True)


def held_out_plan(train_envs: dict, test_envs: dict) -> list[dict[str, list[str]]]:
    """One fold: test = every environment of the test tree; val = one training environment (as make_folds)."""
    clash = sorted(set(train_envs) & set(test_envs))
    if clash:
        raise UserError(f"--test-data holds environments that --data also holds ({', '.join(clash[:3])}): "
                        "the test environments must be unseen")
    names = sorted(train_envs)
    if len(names) < 2:
        raise UserError(f"--data has {len(names)} environment(s); training with --test-data needs at least 2 (train, val)")
    balanced = [e for e in names if min((train_envs[e]["labels"] == 1).sum(), (train_envs[e]["labels"] == 0).sum()) >= 10]
    val = (balanced or names)[:1]
    return [{"test": sorted(test_envs), "val": val, "train": [e for e in names if e not in val]}]


def _run(src, out, scratch, *, command, k, size, width, gan_steps, minutes, seed, test_src=None, adapt=False, adapt_steps=(400,)) -> Path:
    from walkaid.evaluate.real_adapt import choose_steps
    from walkaid.train.adapt import AdaptSettings

    started = time.monotonic()
    envs, imported_fp = read_environments(src, size, scratch, seed)
    if test_src is not None:
        test_envs, test_fp = read_environments(test_src, size, scratch, seed, name="imported-test")
        plan = held_out_plan(envs, test_envs)
        envs = {**envs, **test_envs}
        k = 1
    else:
        plan = make_folds(envs, k, seed)
    fold_minutes = None if minutes is None else minutes / k
    report = Report("real", out, command, "Real images: leave-environments-out (GONet, supervised CNN, autoencoder)"
                    + (", and GONet adapted to each test environment" if adapt else ""))
    report.seeds = {"seed": seed, "fold assignment": seed}
    report.fingerprints = {"images (imported)": imported_fp}
    if test_src is not None:
        report.fingerprints["test images (imported)"] = test_fp
    predictions: dict[str, dict[str, np.ndarray]] = {}  # env -> method -> p
    adapted: dict[str, dict] = {}  # env -> scored mask, p before / after, summary
    fold_info = []
    for i, fold in enumerate(plan):
        fold_dir = scratch / f"fold{i}"
        prepare_fold_dir(fold_dir)
        data_dir = write_fold_dataset(fold_dir / "data", envs, fold)
        positives = sum(int((envs[e]["labels"] == 1).sum()) for e in fold["train"])
        cfg = train_config(size, width, seed, positives, gan_steps=gan_steps, fold_minutes=fold_minutes)
        p_gonet, gonet_info, nets = gonet_fold(fold_dir / "run", data_dir, cfg)
        p_base, base_info = baseline_fold(envs, fold, size, width, fold_minutes, seed)
        settings = AdaptSettings(steps=adapt_steps[0], lam=float(gonet_info["invgen"]["lambda"] or 0.0), seed=seed)
        steps_rows = []
        if adapt and len(adapt_steps) > 1:  # chosen on the fold's validation environment, never on a test one
            val = fold["val"][0]
            chosen, steps_rows = choose_steps(nets, envs[val]["images"], envs[val]["labels"], val, settings, adapt_steps,
                                              fold_dir / "val-adapt.pt")
            settings = replace(settings, steps=chosen)
        start = 0
        for e in fold["test"]:
            n = len(envs[e]["labels"])
            predictions[e] = {"GONet": p_gonet["R+D+F"][start : start + n], **{m: v[start : start + n] for m, v in p_base.items()},
                              **{f"GONet {f}": p_gonet[f][start : start + n] for f in FEATURE_SETS}}
            start += n
            if adapt:
                adapted[e] = _adapted_environment(nets, envs[e]["images"], envs[e]["labels"], e, settings, seed, fold=i)
        fold_info.append({"fold": i, **fold, "gonet": gonet_info, "baselines": base_info,
                          **({"adapt_steps": settings.steps, "adapt_steps_validation": steps_rows} if adapt else {}),
                          "data_fingerprint": json.loads((data_dir / "dataset.json").read_text())["fingerprint"]})
        report.fingerprints[f"fold {i}"] = fold_info[-1]["data_fingerprint"]

    per_env = _per_environment_tables(report, envs, predictions, plan)
    if adapt:
        _adapt_tables(report, envs, adapted)
    else:
        all_y = np.concatenate([envs[e]["labels"] for e in predictions])
        report.data["pooled"] = {"before": _four(np.concatenate([predictions[e]["GONet"] for e in predictions]), all_y)}
        report.data["per_environment"] = {e: {"before": _four(predictions[e]["GONet"], envs[e]["labels"])} for e in predictions}

    _folds_table(report, fold_info, adapt, adapt_steps)
    envs_series = [r["env"] for r in per_env.rows]
    bar_chart(report.figure_path("balanced_accuracy_per_env.png", "Balanced accuracy per unseen test environment."),
              [_short(e) for e in envs_series], {m: [r[f"{m}:balanced"] for r in per_env.rows] for m in METHODS},
              "balanced accuracy", "Leave-environments-out, per test environment")
    report.data.update(folds=fold_info, settings={"folds": k, "image_size": size, "width": width, "latent": LATENT,
                                                  "gan_steps": gan_steps, "minutes": minutes, "source": str(src), "environments": {e: {"free": int((v["labels"] == 1).sum()), "blocked": int((v["labels"] == 0).sum())} for e, v in envs.items()}})
    report.note(f"{len(envs)} environments, {sum(len(v['labels']) for v in envs.values())} images, {k} folds; "
                f"{size} px, width {width}; {gan_steps} GAN steps per fold, InvGen {INVGEN_SHARE:g} of them; "
                + (f"time box {minutes} min in all; " if minutes is not None else "no time box; ")
                + f"{time.monotonic() - started:.0f} s used.")
    report.note("GONet decides at probability 0.5 (the training recipe); the autoencoder's error threshold is chosen "
                "on the validation environment for balanced accuracy; the CNN decides at 0.5.")
    report.note("Labels follow each source's own idea of 'blocked' (see the data's MANIFEST); environments with one "
                "class dominant make per-environment balanced accuracy noisy.")
    return report.write()


def _per_environment_tables(report, envs: dict, predictions: dict, plan: list[dict]):
    """The per-environment and pooled tables of every method, with the floors and the ceiling (added to ``predictions``)."""
    per_env = report.table(
        "Per test environment (each scored by the fold that never saw it)",
        [("env", "environment", ""), ("fold", "fold", ""), ("free", "free", ""), ("blocked", "blocked", "")]
        + [(f"{m}:{c}", f"{m} {c}", "pct") for m in METHODS for c in ("free recall", "blocked recall", "balanced", "AUC")],
        caption="free recall = traversable images called free; blocked recall = blocked images called blocked; "
                "balanced = their mean (one class only: that class's recall); AUC = threshold-free ranking "
                "(P(a free image scores above a blocked one)). " + ENV_REFERENCES,
    )
    fold_of = {e: i for i, f in enumerate(plan) for e in f["test"]}
    for e in sorted(predictions, key=lambda e: (fold_of[e], e)):
        y = envs[e]["labels"]
        row = {"env": e, "fold": fold_of[e], "free": int((y == 1).sum()), "blocked": int((y == 0).sum())}
        for m in METHODS:
            r = metrics.per_class_recall(predictions[e][m], y)
            row.update({f"{m}:free recall": r[1], f"{m}:blocked recall": r[0], f"{m}:balanced": metrics.balanced_accuracy(predictions[e][m], y),
                        f"{m}:AUC": metrics.roc_auc(predictions[e][m], y)})
        per_env.rows.append(row)

    pooled = report.table(
        "All test environments pooled",
        [("method", "method", ""), ("balanced_accuracy", "balanced accuracy", "pct"), ("accuracy", "accuracy", "pct"),
         ("positive_accuracy", "free recall", "pct"), ("negative_accuracy", "blocked recall", "pct"),
         ("precision", "precision (free)", "pct"), ("auc", "AUC (pooled)", ""), ("mean_env_balanced", "mean per-env balanced", "pct"),
         ("mean_env_auc", "mean per-env AUC", ""), ("frames", "images", "")],
        caption="mean per-env: the mean over environments that hold both classes. A pooled AUC mixes environments "
                "whose scores sit at different levels; the per-environment AUC does not.",
    )
    all_y = np.concatenate([envs[e]["labels"] for e in predictions])
    both = [e for e in predictions if len(np.unique(envs[e]["labels"])) == 2]
    for e in predictions:  # the floors and the ceiling, under the same definitions
        y = envs[e]["labels"].astype(np.float64)
        predictions[e].update({m: f(y) for m, f in REFERENCES.items()})
    for m in list(METHODS) + [f"GONet {f}" for f in FEATURE_SETS] + list(REFERENCES):
        p = np.concatenate([predictions[e][m] for e in predictions])
        row = {"method": m, **metrics.scores(p, all_y)}
        row["mean_env_balanced"] = float(np.mean([metrics.balanced_accuracy(predictions[e][m], envs[e]["labels"]) for e in both])) if both else None
        row["mean_env_auc"] = float(np.mean([metrics.roc_auc(predictions[e][m], envs[e]["labels"]) for e in both])) if both else None
        pooled.rows.append(row)
    return per_env


def _folds_table(report, fold_info: list[dict], adapt: bool, adapt_steps) -> None:
    """The folds: what each trained on and for how long, and (with --adapt) the adaptation steps chosen on its validation environment."""
    folds_table = report.table("Folds", [("fold", "fold", ""), ("train", "train environments", ""), ("val", "val", ""),
                                         ("test", "test", ""), ("gan_steps", "GAN steps", ""), ("gan_s", "GAN s", ""),
                                         ("invgen_steps", "InvGen steps", ""), ("stopped", "stopped by", ""),
                                         ("train_images", "labelled train images", "")]
                              + ([("adapt_steps", "adaptation steps (val env balanced per candidate)", "")] if adapt else []))
    for f in fold_info:
        if adapt:
            tried = ", ".join(f"{r['steps']}: {100 * r['balanced_accuracy']:.1f}%" for r in f["adapt_steps_validation"])
            why = f" ({tried})" if tried else (" (the validation environment cannot score: too few images of a class)"
                                               if len(adapt_steps) > 1 else "")
            f_steps = {"adapt_steps": f"{f['adapt_steps']}{why}"}
        else:
            f_steps = {}
        folds_table.rows.append({**f_steps, "fold": f["fold"], "train": ", ".join(_short(e) for e in f["train"]), "val": ", ".join(_short(e) for e in f["val"]),
                                 "test": ", ".join(_short(e) for e in f["test"]), "gan_steps": f["gonet"]["gan"]["steps"],
                                 "gan_s": f["gonet"]["gan"]["elapsed_s"], "invgen_steps": f["gonet"]["invgen"]["steps"],
                                 "stopped": f"GAN {f['gonet']['gan']['stopped_by']}, InvGen {f['gonet']['invgen']['stopped_by']}"
                                            + (" (trained by an earlier run in --work)" if f["gonet"]["reused"] else ""),
                                 "train_images": f["gonet"]["classifier_train_frames"]})


def _adapted_environment(nets, images: np.ndarray, labels: np.ndarray, env: str, settings, seed: int, *, fold: int) -> dict:
    """One test environment adapted on a seeded half of its free images and scored on the rest.

    The images it was adapted on are left out of its scores (``scored`` marks the others); p
    before adapting, from the head on the tuned networks (logit shifted), from the residual
    of the untuned networks, and from every one-class rule on the tuned ones.
    """
    from walkaid.evaluate.real_adapt import (RULES, SUITE_RULE, adapt_environment, adapt_split, gonet_logits, residual_energy,
                                             residual_maps)
    from walkaid.train.adapt import sigmoid

    learn = adapt_split(labels, seed, env)
    scored = images[~learn]
    unsure = np.full(len(scored), 0.5 + 1e-6)  # without images to adapt on: called free
    if not learn.any():  # too few free images to adapt on (MIN_FREE_TO_ADAPT): scored as it is
        tuned, summary = nets, {"train_images": 0, "held_out_images": 0, "logit_offset": 0.0, "residual_threshold": None,
                                "residual_threshold_untuned": None, "rule_thresholds": {}}
        rules, untuned = {rule: unsure for rule in RULES}, unsure
    else:
        tuned, summary, one_class = adapt_environment(nets, images[learn], settings)
        rules = one_class.probabilities(residual_maps(tuned, scored))
        untuned = metrics.anomaly_probability(residual_energy(nets, scored), summary["residual_threshold_untuned"])
    return {"scored": ~learn, "before": sigmoid(gonet_logits(nets, scored)),
            "after_head": sigmoid(gonet_logits(tuned, scored) + summary["logit_offset"]),
            "untuned_residual": untuned, "after_residual": rules[SUITE_RULE], "rules": rules,
            "summary": {"fold": fold, "adapt_images": int(learn.sum()), **summary}}


def _four(p: np.ndarray, y: np.ndarray) -> dict:
    """The four numbers results.json keeps per environment and pooled."""
    recall = metrics.per_class_recall(p, y)
    return {"balanced_accuracy": metrics.balanced_accuracy(p, y), "free_recall": recall[1], "blocked_recall": recall[0],
            "roc_auc": metrics.roc_auc(p, y), "images": int(len(y))}


# The decisions scored before and after adapting (walkaid.evaluate.real_adapt); "after" is the headline.
ADAPTED = {"before": "GONet before adapting", "after_head": "GONet head on the tuned networks, logit shifted",
           "untuned_residual": "GONet R one-class, not fine-tuned", "after_residual": "GONet R one-class after adapting, R 10%",
           "after": "GONet one-class after adapting, rule chosen on the other environments"}


def _adapt_tables(report: Report, envs: dict, adapted: dict) -> None:
    """Before and after adapting to each test environment, on the images it was not adapted on."""
    from walkaid.evaluate.real_adapt import POINTS, READS, RULES, choose_rules

    labels = {e: envs[e]["labels"][a["scored"]] for e, a in adapted.items()}
    chosen = choose_rules({e: a["rules"] for e, a in adapted.items()}, labels)
    for e, a in adapted.items():
        a["after"] = a["rules"][chosen[e]]
    env_table = report.table(
        "Adapted to each test environment (scored on the images not adapted on)",
        [("env", "environment", ""), ("adapt", "free images adapted on", ""), ("free", "scored free", ""),
         ("blocked", "scored blocked", ""), ("rule", "rule chosen on the other environments", "")]
        + [(f"{w}:{c}", f"{c} {w.replace('_', ' ')}", "pct") for c in ("balanced", "AUC") for w in ADAPTED],
        caption="A fixed seeded half of each test environment's free images is adapted on (three quarters fine-tune "
                "InvGen and Gen, a quarter sets the operating point); the other free images and every blocked one "
                "are scored. No blocked image is seen first. before: the fold's GONet at 0.5; after head: the same "
                "head on the tuned networks, its logit shifted so that at most 10% of the held-out free images are "
                "called blocked; R one-class: the residual |I - I'| alone, called blocked above the threshold set on "
                "the held-out free images, with the untuned and the tuned generator; after: the one-class rule "
                "chosen for this environment by the other environments' labels (table below). Free and blocked "
                "recalls: results.json. " + ENV_REFERENCES,
    )
    per_env, ys, ps = {}, [], {w: [] for w in ADAPTED}
    for e in sorted(adapted):
        a, y = adapted[e], labels[e]
        per_env[e] = {w: _four(a[w], y) for w in ADAPTED} | {"chosen_rule": chosen[e],
                                                             "rules": {r: _four(a["rules"][r], y) for r in RULES},
                                                             "adaptation": a["summary"]}
        row = {"env": e, "adapt": a["summary"]["adapt_images"], "free": int((y == 1).sum()), "blocked": int((y == 0).sum()),
               "rule": chosen[e]}
        for w in ADAPTED:
            row.update({f"{w}:balanced": per_env[e][w]["balanced_accuracy"], f"{w}:AUC": per_env[e][w]["roc_auc"]})
            ps[w].append(a[w])
        env_table.rows.append(row)
        ys.append(y)
    y_all = np.concatenate(ys)
    both = [i for i, y in enumerate(ys) if len(np.unique(y)) == 2]
    floors = [(m, m, [f(y.astype(np.float64)) for y in ys]) for m, f in REFERENCES.items()]

    def pooled_rows(table, decisions) -> dict:
        out = {}
        for key, title, per in decisions + floors:
            out[key] = _four(np.concatenate(per), y_all)
            mean_env = float(np.mean([metrics.balanced_accuracy(per[i], ys[i]) for i in both])) if both else None
            table.rows.append({"method": title, **out[key], "mean_env_balanced": mean_env,
                               "chosen": sum(c == key for c in chosen.values()) if key in RULES else None})
        return out

    columns = [("method", "method", ""), ("balanced_accuracy", "balanced accuracy", "pct"), ("free_recall", "free recall", "pct"),
               ("blocked_recall", "blocked recall", "pct"), ("roc_auc", "AUC (pooled)", ""),
               ("mean_env_balanced", "mean per-env balanced", "pct"), ("images", "images", "")]
    pooled = pooled_rows(report.table("Adapted: all test environments pooled (the scored images)", columns,
                                      caption="The floors (always free, always blocked) and the ceiling (the labels) "
                                              "on the same images."),
                         [(w, t, ps[w]) for w, t in ADAPTED.items()])
    rules_table = report.table(
        "The one-class rules after adapting, each on every test environment",
        columns + [("chosen", "chosen for (environments)", "")],
        caption="Reads: " + "; ".join(f"{k} = {v}" for k, v in READS.items()) + ". Operating points, set on the "
                "held-out free images: " + "; ".join(f"{k} = {v}" for k, v in POINTS.items()) + ". Each environment "
                "is scored by the rule with the best pooled balanced accuracy on the other environments (its own "
                "labels never choose; ties go to the earlier row); that is the headline row 'after' above. A row "
                "here applies one rule to every environment: choosing a row by this table would choose on the "
                "test labels.")
    per_rule = [(r, r, [adapted[e]["rules"][r] for e in sorted(adapted)]) for r in RULES]
    pooled["rules"] = {k: v for k, v in pooled_rows(rules_table, per_rule).items() if k in RULES}
    report.data["pooled"] = pooled
    report.data["per_environment"] = per_env


def _short(env: str) -> str:
    """'owner__repo' -> 'owner' (table width)."""
    return env.split("__")[0]
