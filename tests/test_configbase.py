"""The config framework both configs use: strict sections, file:line errors, the commented writer."""

import pytest

from walkaid.configbase import ConfigError
from walkaid.train.config import load_train_config, parse_train_config, preset


def test_training_config_errors_name_the_file_line_key_and_what_is_allowed():
    text = "gan:\n  epochs: 3\n  lr: -1\n"
    with pytest.raises(ConfigError) as err:
        parse_train_config(text, "t.yaml")
    assert err.value.problems == ["t.yaml:3: gan.lr: -1 is not allowed: Input should be greater than 0 (Adam learning rate)"]


def test_training_configs_are_strict_and_refuse_duplicates_and_aliases():
    for text, needle in [("gan:\n  epochs: '3'\n", "t.yaml:2: gan.epochs: '3' is not allowed"),
                         ("gan:\n  epochs: 3\ngan:\n  lr: 0.1\n", "t.yaml:3: gan: duplicate key (first given at line 1)"),
                         ("gan: &g {epochs: 3}\ninvgen: *g\n", "t.yaml:2: YAML aliases (*g) are not allowed in a training config")]:
        with pytest.raises(ConfigError) as err:
            parse_train_config(text, "t.yaml")
        assert needle in str(err.value), (text, str(err.value))


def test_a_walkaid_config_or_a_walk_given_as_a_training_config_is_one_line():
    """Found by a developer walk-through: `walkaid config default`'s file as --config gave 8 lines of unknown keys."""
    from walkaid.config import default_config_text

    with pytest.raises(ConfigError) as err:
        parse_train_config(default_config_text(), "w.yaml")
    assert err.value.problems == ["w.yaml: a walkaid config (for `walkaid run --config`), not a training config; "
                                  "`walkaid train --print-preset cpu` writes one"]
    from walkaid.config import WalkaidConfig
    from walkaid.train.config import WALKAID_ONLY_KEYS, TrainConfig

    assert WALKAID_ONLY_KEYS == set(WalkaidConfig.model_fields) - set(TrainConfig.model_fields)
    with pytest.raises(ConfigError) as err:
        parse_train_config("format: walkaid-walk/1\nfps: 3.0\ncamera:\n  model: equidistant\n", "walk.yaml")
    assert len(err.value.problems) == 1 and "a recorded walk's walk.yaml" in err.value.problems[0]  # its camera: no matter
    with pytest.raises(ConfigError) as err:  # `preset` is a training config's key: the typo is named as before (a review)
        parse_train_config("preset: cpu\nepoch: 3\n", "t.yaml")
    assert len(err.value.problems) == 1 and err.value.problems[0].startswith("t.yaml:2: epoch: unknown key"), err.value.problems


def test_a_training_config_key_given_twice_has_the_value_it_replaced_checked():
    with pytest.raises(ConfigError) as err:
        parse_train_config("gan:\n  epochs: -3\n  epochs: 2\n", "t.yaml")
    assert [line.split(": ", 2)[:2] for line in err.value.problems] == [["t.yaml:2", "gan.epochs"], ["t.yaml:3", "gan.epochs"]]
    assert "-3 is not allowed" in err.value.problems[0] and "(line 3 gives the key again)" in err.value.problems[0]
    with pytest.raises(ConfigError) as err:  # a top-level key that is not a section (found by a review)
        parse_train_config("seed: -1\nseed: 3\n", "t.yaml")
    assert err.value.problems[0].startswith("t.yaml:1: seed: -1 is not allowed")
    assert err.value.problems[1] == "t.yaml:2: seed: duplicate key (first given at line 1); give each key once"


def test_an_exponent_is_a_number_and_a_missing_file_says_how_to_make_one(tmp_path):
    assert parse_train_config("gan:\n  lr: 2e-4\n", "t.yaml").gan.lr == 2e-4
    with pytest.raises(ConfigError, match=r"no such config file \(a preset: .*--print-preset cpu > none.yaml"):
        load_train_config(str(tmp_path / "none.yaml"))


def test_an_unknown_preset_in_a_file_names_its_line():
    with pytest.raises(ConfigError, match=r"^t.yaml:2: preset: unknown training preset 'huge'"):
        parse_train_config("seed: 1\npreset: huge\n", "t.yaml")
    assert parse_train_config("preset: tiny\nseed: 3\n", "t.yaml") == preset("tiny").model_copy(update={"seed": 3})


def test_walkaid_train_with_a_bad_config_is_one_line_naming_its_line_and_writes_nothing(tmp_path, capsys):
    from walkaid.cli import main

    config = tmp_path / "train.yaml"
    config.write_text("seed: 1\ngan:\n  lr: -1\n")
    assert main(["train", "all", "--config", str(config), "--data", str(tmp_path / "data"), "--out", str(tmp_path / "run")]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("walkaid:")]
    assert errors == [f"walkaid: error: {config}:3: gan.lr: -1 is not allowed: Input should be greater than 0 (Adam learning rate)"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["train.yaml"]
