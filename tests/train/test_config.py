import pytest

from walkaid.errors import UserError
from walkaid.train.config import PRESETS, load_train_config, parse_train_config, preset, preset_yaml


@pytest.mark.parametrize("name", list(PRESETS))
def test_printed_preset_reads_back_as_the_same_config(name):
    assert parse_train_config(preset_yaml(name), name) == preset(name)


def test_preset_sizes():
    assert (preset("tiny").model.image_size, preset("tiny").model.width) == (32, 8)
    assert (preset("cpu").model.image_size, preset("cpu").model.width) == (64, 32)
    assert (preset("paper").model.image_size, preset("paper").model.width) == (128, 64)
    assert preset("cpu").gan.max_minutes is not None


def test_a_file_can_start_from_a_preset_and_override_one_key(tmp_path):
    file = tmp_path / "t.yaml"
    file.write_text("preset: cpu\ngan:\n  max_minutes: 3\n")
    cfg = load_train_config(str(file))
    assert cfg.gan.max_minutes == 3 and cfg.model.width == 32 and cfg.gan.lr == preset("cpu").gan.lr


@pytest.mark.parametrize(
    "text, needle",
    [("gan:\n  epoch: 3\n", "gan.epoch: unknown key"), ("model:\n  image_size: 40\n", "multiple of 16"),
     ("invgen:\n  lambdas: [1.5]\n", "[0, 1]"), ("preset: huge\n", "unknown training preset"),
     ("temporal:\n  features: R+X\n", "temporal.features: 'R+X' is not allowed"), ("- 1\n", "mapping"),
     ("classifier:\n  balance_types: true\n  truth_labels: false\n", "needs truth_labels: true"),
     ("temporal:\n  balance_types: true\n  balance: false\n", "needs balance: true")],
)
def test_bad_configs_are_one_clear_error(text, needle):
    with pytest.raises(UserError) as err:
        parse_train_config(text, "t.yaml")
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_every_contradiction_between_a_training_configs_keys_is_listed():
    """Both sections' checks between their keys, in one run, through Section.cross_field_problems (a guard: the
    pydantic validators they replaced listed these two as well)."""
    from walkaid.configbase import ConfigError
    from walkaid.train.config import parse_train_config

    text = "classifier:\n  balance_types: true\n  truth_labels: false\ntemporal:\n  balance_types: true\n  balance: false\n"
    with pytest.raises(ConfigError) as err:
        parse_train_config(text, "t.yaml")
    assert err.value.problems == [
        "t.yaml:2: classifier: balance_types weighs the truth-labelled frames: it needs truth_labels: true",
        "t.yaml:5: temporal: balance_types divides the untraversable frames' weight by kind: it needs balance: true",
    ]


def test_an_empty_section_keeps_the_presets_values_and_an_empty_preset_is_refused():
    """Found by a review: a section whose keys were all commented out replaced the preset's section with the
    class defaults (a cpu run that would have trained a 128 px model)."""
    from walkaid.configbase import ConfigError

    assert parse_train_config("preset: cpu\nmodel:\n#  width: 32\n", "t.yaml").model == preset("cpu").model
    with pytest.raises(ConfigError, match="t.yaml:1: preset: no preset named"):
        parse_train_config("preset:\n", "t.yaml")


def test_a_key_given_twice_in_a_training_config_is_listed_beside_its_other_problems():
    from walkaid.configbase import ConfigError

    with pytest.raises(ConfigError) as err:
        parse_train_config("preset: tiny\ngan:\n  lr: 1\ngan:\n  lr: -1\n", "t.yaml")
    assert len(err.value.problems) == 2, err.value.problems
    assert err.value.problems[0] == "t.yaml:4: gan: duplicate key (first given at line 2); give each section once: put its keys together under one, or replace the old section with the one pasted in"
    assert err.value.problems[1].startswith("t.yaml:5: gan.lr: -1")


def test_a_bad_preset_is_listed_with_a_key_given_twice():
    from walkaid.configbase import ConfigError

    with pytest.raises(ConfigError) as err:
        parse_train_config("gan:\n  lr: 1\ngan:\n  lr: 2\npreset: nope\n", "t.yaml")
    assert [p.split(": ")[0] + ": " + p.split(": ")[1] for p in err.value.problems] == ["t.yaml:3: gan", "t.yaml:5: preset"]
