"""Training GONet and GONet+T: one module per stage.

    gan.py         stage 1: DCGAN on automatically labelled positives
    invgen.py      stage 2: InvGen with Gen and Dis frozen, lambda chosen on validation
    classifier.py  stage 3: GONet heads on the hand-labelled set, every feature ablation
    reannotate.py  GONet labels the unlabelled frames; epsilon
    temporal.py    stage 5: GONet+T (GONet+TS for stereo) on sequences
    pipeline.py    the stages in order, the checks before them, summary and final checkpoints
    inherit.py     a new run that takes the GAN and InvGen of a trained checkpoint (--gan-from)
    config.py      the strict training config and its presets (tiny, cpu, gpu, paper)
    data.py        reading the dataset; features.py the frozen-feature cache
    run.py         the run directory; loop.py what the loops share; distributed.py torchrun/DDP
    commands.py    `walkaid train`

Build the cpu model from a dataset folder::

    walkaid train all --config cpu --data data/sim --out runs/cpu
    walkaid train all --resume runs/cpu          # after Ctrl-C, SIGTERM or a crash
    walkaid train all --config heads.yaml --data data/sim --gan-from runs/cpu/gonet-t.ckpt --out runs/heads

Several GPUs::

    torchrun --nproc_per_node 4 -m walkaid train all --config paper --data DATA --device cuda --out runs/paper
"""
