"""`walkaid train {gan,invgen,classifier,reannotate,temporal,all}`: the training command."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from walkaid.errors import UserError
from walkaid.resources import shipped_or_given

TARGETS = ("gan", "invgen", "classifier", "reannotate", "temporal", "all")
# walkaid.train.config.PRESETS' names, written out so that `walkaid --help` need not import pydantic (a test keeps them equal)
PRESET_NAMES = ("tiny", "cpu", "gpu", "paper")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train GONet / GONet+T from a dataset folder",
        description="Train the GAN, InvGen, the GONet classifier (every feature ablation), re-annotate, then "
        "GONet+T. Each stage checkpoints; --resume RUN continues where a run stopped. "
        "Several GPUs: torchrun --nproc_per_node N -m walkaid train ...",
        epilog="Example: walkaid train all --config cpu --data data/sim --out runs/cpu",
    )
    p.add_argument("stage", nargs="?", choices=TARGETS, help="which stage(s): all = the whole pipeline")
    p.add_argument("--config", metavar="PRESET|FILE", help=f"{', '.join(PRESET_NAMES)}, or a YAML file (default: cpu)")
    p.add_argument("--data", metavar="DIR", help="dataset folder (walkaid dataset build); default: the config's dataset")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto", help="auto = cuda when present")
    p.add_argument("--resume", metavar="RUN", help="continue this run directory with its own config.yaml")
    p.add_argument("--out", metavar="RUN_DIR", help="the new run directory (needed for a new run; --resume continues one in place)")
    p.add_argument("--gan-from", metavar="CKPT", type=shipped_or_given,
                   help="a new `train all` run takes the GAN and InvGen of this checkpoint (a run's gonet-t.ckpt, or "
                        "models/gonet-t.ckpt) as they are, and trains only the heads and GONet+T: minutes instead of an hour")
    p.add_argument("--print-preset", metavar="NAME", help=f"print a preset ({', '.join(PRESET_NAMES)}) as an editable YAML file and exit")
    p.add_argument("--threads", type=int, default=1, metavar="N",
                   help="CPU threads for torch and OpenCV (default 1: on cores shared with other work, 2 threads ran 3x slower than 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_train)


def torch_device(name: str):
    """The torch device for ``--device`` (auto, cpu or cuda); a UserError when CUDA is asked for and absent."""
    import torch

    if name == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda: no CUDA device is available here (use --device cpu)")
    return torch.device("cuda" if name == "cuda" or (name == "auto" and torch.cuda.is_available()) else "cpu")


def _train(args: argparse.Namespace) -> int:
    from walkaid.train.config import preset_yaml

    if args.print_preset:
        if args.stage or args.out or args.resume:
            raise UserError("--print-preset only prints a preset's YAML (redirect it to a file: > my.yaml); "
                            "give no stage, --out or --resume with it")
        sys.stdout.write(preset_yaml(args.print_preset))
        return 0
    _check_arguments(args)

    import torch

    from walkaid.threads import use_threads
    from walkaid.train.distributed import barrier, setup_from_env
    from walkaid.train.inherit import inherit_gan
    from walkaid.train.loop import Interrupted, graceful_stop
    from walkaid.train.pipeline import run_stages
    from walkaid.train.run import Context

    use_threads(args.threads)
    device = torch_device(args.device)
    dist = setup_from_env(device.type)
    if device.type == "cuda":
        device = torch.device("cuda", dist.local_rank)
        torch.cuda.set_device(device)
    run, cfg, ds, source = _resumed_run(args, dist) if args.resume else _new_run(args, device, dist)
    run.note_command(sys.argv[1:], str(device))
    ctx = Context(run, cfg, ds, device, dist, progress=not args.no_progress)
    if args.gan_from and dist.is_main:
        inherit_gan(ctx, args.gan_from, source)
    barrier(dist)
    try:
        with graceful_stop():
            run_stages(ctx, args.stage)
    except Interrupted as exc:
        print(f"walkaid: {exc}; continue with: walkaid train {args.stage} --resume {run.path}", file=sys.stderr)
        return exc.exit_code
    finally:
        if dist.active:
            torch.distributed.destroy_process_group()
    if dist.is_main:
        done = run.path / ("summary.md" if (run.path / "summary.md").is_file() else "run.json")
        print(f"walkaid train {args.stage}: done; run directory {run.path} (see {done.name})")
    return 0


def _check_arguments(args: argparse.Namespace) -> None:
    """The options against each other, before anything heavy is imported."""
    from walkaid.config import MAX_THREADS

    if not args.stage:
        raise UserError(f"name what to train: walkaid train {{{','.join(TARGETS)}}} (or --print-preset NAME)")
    if args.resume and args.out:
        raise UserError("--resume RUN continues RUN in place; --out is for a new run (give one of them)")
    if not args.resume and args.stage not in ("gan", "all"):
        raise UserError(f"a new run starts with `train gan` or `train all`; `train {args.stage}` continues one: add --resume RUN")
    if not args.resume and not args.out:  # nothing is written into the current folder unless asked
        raise UserError(f"a new run needs --out RUN_DIR, the new run directory (e.g. --out runs/{args.stage}); "
                        "--resume RUN continues one")
    if args.gan_from and (args.resume or args.stage != "all"):
        raise UserError("--gan-from starts a new run that trains everything after the GAN: use it with `train all` (a new run), not with --resume or another stage")
    if args.resume and args.config:
        raise UserError(f"--resume uses {args.resume}/config.yaml (edit that file to change a resumed run); drop --config")
    if not 1 <= args.threads <= MAX_THREADS:
        raise UserError(f"--threads must be 1 to {MAX_THREADS}, got {args.threads}")


def _resumed_run(args: argparse.Namespace, dist):
    """(run, config, dataset, None) of ``--resume RUN``: its own config, and the dataset it started on, unchanged.

    That dataset is the one run.json names; --data, or an edited dataset: in config.yaml, may name it where it moved,
    never another one."""
    from walkaid.data.dataset import fingerprint
    from walkaid.train.data import check_model_fits, open_dataset
    from walkaid.train.run import Run

    run, cfg = Run.open(args.resume, dist.is_main)
    was = run.info.get("config_dataset", cfg.dataset)  # config.yaml's dataset: as the run started (--data overrides it)
    edited = cfg.dataset if not args.data and cfg.dataset != was else None  # then checked as --data is
    undo = f"set dataset: back to {'null' if was is None else was}"
    if edited and not Path(edited).is_dir():
        raise UserError(f"{args.resume}/config.yaml: dataset: {edited}: no such dataset folder; the run trains on the one "
                        f"its run.json names ({run.info.get('dataset')}): {undo}")
    given = args.data or edited
    data = given or run.info.get("dataset")
    if not given and data and not Path(data).is_dir():
        raise UserError(f"{args.resume} was started on the dataset {data}, which is no longer there: if it moved, "
                        "resume with --data and its new place")
    ds = open_dataset(data)
    now = fingerprint(ds.path)  # the arrays themselves, not only dataset.json's word: a damaged or edited file is not the data
    if now != ds.fingerprint:
        raise UserError(f"{ds.path}: its arrays changed since it was built (fingerprint {now[:12]}..., dataset.json "
                        f"says {ds.fingerprint[:12]}...): rebuild it, or resume with the data the run started with")
    if run.info.get("data_fingerprint") not in (None, ds.fingerprint):
        started = f"{args.resume} was started on dataset {str(run.info['data_fingerprint'])[:12]}..."
        if args.data:
            raise UserError(f"--data {data}: dataset {ds.fingerprint[:12]}..., but {started}; a run trains on one dataset: "
                            "leave --data out, or start a new run")
        if edited:
            raise UserError(f"{args.resume}/config.yaml: dataset: {data} is dataset {ds.fingerprint[:12]}..., but {started}; "
                            f"a run trains on one dataset: {undo}, or start a new run")
        raise UserError(f"{data}: now holds dataset {ds.fingerprint[:12]}..., but {started} (rebuilt since?); a run "
                        "trains on one dataset: pass --data with that one, or start a new run")
    check_model_fits(ds, cfg.model.image_size, cfg.model.channels)
    if given and dist.is_main:  # the same data (checked above), perhaps moved: remember where
        run.update_info(dataset=str(Path(given).resolve()))
    return run, cfg, ds, None


def _new_run(args: argparse.Namespace, device, dist):
    """(run, config, dataset, --gan-from source) of a new run, everything checked before its folder is made."""
    from walkaid.train.config import load_train_config
    from walkaid.train.data import check_model_fits, open_dataset
    from walkaid.train.distributed import barrier, broadcast
    from walkaid.train.inherit import check_source
    from walkaid.train.pipeline import check_data, stages_for
    from walkaid.train.run import Context, Run

    cfg = load_train_config(args.config or "cpu")
    data = args.data or cfg.dataset
    if not data:
        raise UserError("no dataset: pass --data DIR (a `walkaid dataset build` folder) or set dataset: in the config")
    ds = open_dataset(data)
    check_model_fits(ds, cfg.model.image_size, cfg.model.channels)
    probe = Context(Run(".", False), cfg, ds, device, dist)  # checks before anything is written
    taken = ("gan", "invgen") if args.gan_from else ()
    check_data(probe, tuple(s for s in stages_for(args.stage) if s not in taken))
    source = check_source(args.gan_from, probe) if args.gan_from else None
    out = broadcast(dist, args.out)
    run = Run.create(out, cfg, ds, device.type, dist.is_main) if dist.is_main else None
    barrier(dist)
    return run or Run(out, False), cfg, ds, source
