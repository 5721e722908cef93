import pytest

from tests.train.helpers import make_dataset, tiny_context

# The tiny preset, shortened further: the suites need trained checkpoints, not good ones.
FAST = {
    "gan": {"epochs": 4},
    "invgen": {"lambdas": [0.1], "sweep_epochs": 1, "epochs": 2},
    "classifier": {"epochs": 15, "patience": 5},
    "reannotate": {"epochs": 5, "patience": 3},
    "temporal": {"epochs": 2},
}


def _train(tmp_path_factory, name: str, channels: int):
    from walkaid.train.pipeline import run_stages

    root = tmp_path_factory.mktemp(name)
    data = make_dataset(root / "data", channels=channels, seed=channels)
    ctx = tiny_context(root / "run", data, FAST)
    run_stages(ctx, "all")
    return ctx.run.path


@pytest.fixture(scope="session")
def mono_run(tmp_path_factory):
    """A tiny mono run with every stage complete (its dataset path is in run.json)."""
    return _train(tmp_path_factory, "mono", 3)


@pytest.fixture(scope="session")
def stereo_run(tmp_path_factory):
    return _train(tmp_path_factory, "stereo", 6)
