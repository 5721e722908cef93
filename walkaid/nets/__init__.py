"""Plain PyTorch networks of the GONet family. No training code here: training imports these."""

from walkaid.nets.gan import Dis, GanConfig, Gen, InvGen, init_dcgan_weights
from walkaid.nets.gonet import (
    FEATURE_SETS,
    ClassifierHead,
    FeatureExtractor,
    Features,
    GONet,
    GONetConfig,
    GONetT,
    GONetTConfig,
    TemporalHead,
    build_gonet,
    build_gonet_t,
    merge_temporal_heads,
    parse_features,
    residual_energies,
)

__all__ = [
    "FEATURE_SETS",
    "ClassifierHead",
    "Features",
    "TemporalHead",
    "build_gonet",
    "build_gonet_t",
    "init_dcgan_weights",
    "merge_temporal_heads",
    "parse_features",
    "Dis",
    "FeatureExtractor",
    "GONet",
    "GONetConfig",
    "GONetT",
    "GONetTConfig",
    "GanConfig",
    "Gen",
    "InvGen",
    "residual_energies",
]
