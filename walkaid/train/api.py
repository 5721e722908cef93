"""What the rest of walkaid may use of training: the public functions, in one place.

``walkaid evaluate`` rebuilds the paper's experiments from the training stages' own pieces
(the datasets, the frozen feature cache, the heads, the temporal model, the run folder). It
imports them from here rather than from the stage modules, so the stages can change their
insides freely as long as these names keep their meaning:

    open_dataset, load_images, to_float, check_model_fits     reading a dataset for a model (data.py)
    TrainConfig                                               the training config (config.py)
    Run, Context                                              a run folder and a stage's context (run.py)
    run_stages                                                the stages in order (pipeline.py)
    gan_config, load_gan, load_invgen                         the trained generator and its inverse
    run_feature_stores                                        the frozen features of every split (features.py)
    labelled_train_set, fit_head, predict, eval_frames        GONet heads (classifier.py)
    stream                                                    GONet+T through a walk (temporal.py)
    epoch_batches                                             the shuffled batches of an epoch (loop.py)
"""

from walkaid.train.classifier import eval_frames, fit_head, labelled_train_set, predict
from walkaid.train.config import TrainConfig
from walkaid.train.data import check_model_fits, load_images, open_dataset, to_float
from walkaid.train.features import run_feature_stores
from walkaid.train.gan import gan_config, load_gan
from walkaid.train.invgen import load_invgen
from walkaid.train.loop import epoch_batches
from walkaid.train.pipeline import run_stages
from walkaid.train.run import Context, Run
from walkaid.train.temporal import stream

__all__ = [
    "Context", "Run", "TrainConfig", "check_model_fits", "epoch_batches", "eval_frames", "fit_head", "gan_config",
    "labelled_train_set", "load_gan", "load_images", "load_invgen", "open_dataset", "predict", "run_feature_stores",
    "run_stages", "stream", "to_float",
]
