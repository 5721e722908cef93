import pytest

from walkaid.config import SENSITIVITY_PRESETS, HysteresisConfig
from walkaid.runtime.hysteresis import Hysteresis, HysteresisSettings, Safety


def run(settings, probabilities, rate_hz=3.0):
    """States after each sample of a 3 Hz sequence."""
    h = Hysteresis(settings)
    return [h.update(p, i / rate_hz) for i, p in enumerate(probabilities)]


def first_unsafe(states):
    return next((i for i, s in enumerate(states) if s is Safety.UNSAFE), None)


S, U = Safety.SAFE, Safety.UNSAFE


def test_enters_only_after_dwell_and_leaves_only_after_exit_dwell():
    settings = HysteresisSettings(t_enter=0.4, t_exit=0.6, dwell_enter_s=0.6, dwell_exit_s=1.0)
    states = run(settings, [0.9, 0.2, 0.2, 0.2, 0.2, 0.7, 0.7, 0.7, 0.7, 0.7])
    # below from t=1/3; 0.6 s later is sample 3 (t=1.0); above from sample 5 (t=5/3), 1 s later = sample 8
    assert states == [S, S, S, U, U, U, U, U, S, S]


def test_a_single_bad_frame_does_not_warn_and_the_timer_restarts():
    settings = HysteresisSettings(0.4, 0.6, dwell_enter_s=0.6, dwell_exit_s=0.0)
    assert first_unsafe(run(settings, [0.2, 0.2, 0.9, 0.2, 0.2, 0.9])) is None
    assert first_unsafe(run(settings, [0.2, 0.2, 0.5, 0.2, 0.2, 0.2])) == 5  # in-between also restarts


def test_probability_between_thresholds_holds_the_state():
    settings = HysteresisSettings(0.4, 0.6, 0.0, 0.0)
    assert run(settings, [0.3, 0.5, 0.55, 0.45, 0.59, 0.61]) == [U, U, U, U, U, S]
    assert run(settings, [0.7, 0.5, 0.41, 0.45]) == [S, S, S, S]


def test_zero_dwell_reacts_on_the_same_sample():
    assert run(HysteresisSettings(0.4, 0.6, 0.0, 0.0), [0.39, 0.61]) == [U, S]


def test_reset_returns_to_safe_and_forgets_pending_dwell():
    h = Hysteresis(HysteresisSettings(0.4, 0.6, 0.6, 1.0))
    h.update(0.1, 0.0)
    h.reset()
    assert h.update(0.1, 0.5) is S  # the 0.5 s since the first low sample no longer counts
    assert h.update(0.1, 1.1) is U


def test_thresholds_must_be_ordered():
    with pytest.raises(ValueError):
        HysteresisSettings(0.6, 0.5, 0.0, 0.0)


@pytest.mark.parametrize("preset", sorted(SENSITIVITY_PRESETS))
def test_each_preset_resolves_and_behaves_as_described(preset):
    values = HysteresisConfig(sensitivity=preset).resolved()
    assert values == SENSITIVITY_PRESETS[preset]
    settings = HysteresisSettings(**values)
    # A hazard whose p sits just below the preset's own t_enter is caught after its dwell.
    low = values["t_enter"] - 0.01
    states = run(settings, [0.95] + [low] * 12)
    expected_tick = 1 + next(k for k in range(12) if k / 3 + 1e-6 >= values["dwell_enter_s"])
    assert first_unsafe(states) == expected_tick


def test_presets_order_sensitivity():
    """On one ambiguous sequence, sensitive warns first, quiet last (or not at all)."""
    probabilities = [0.9, 0.5, 0.5, 0.42, 0.42, 0.42, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]
    onset = {name: first_unsafe(run(HysteresisSettings(**HysteresisConfig(sensitivity=name).resolved()), probabilities))
             for name in SENSITIVITY_PRESETS}
    assert onset["sensitive"] < onset["standard"] < onset["quiet"]


def test_quiet_ends_an_alarm_no_later_than_standard():
    """A quiet preset with a higher t_exit and a longer dwell_exit_s held every alarm on into clear walking:
    on the tuning walks it raised 8.8 false alarms per 10 min against the standard preset's 2.2."""
    probabilities = [0.9] * 3 + [0.2] * 9 + [0.62] * 12  # an obstacle, then a clear way with p at 0.62
    unsafe = {name: run(HysteresisSettings(**HysteresisConfig(sensitivity=name).resolved()), probabilities)
              for name in SENSITIVITY_PRESETS}
    ends = {name: max(k for k, state in enumerate(states) if state is Safety.UNSAFE) for name, states in unsafe.items()}
    assert ends["quiet"] <= ends["standard"] < len(probabilities) - 1  # standard ends it; quiet no later


def test_raw_values_override_the_preset():
    cfg = HysteresisConfig(sensitivity="quiet", dwell_enter_s=0.0)
    values = cfg.resolved()
    assert values["dwell_enter_s"] == 0.0 and values["t_enter"] == SENSITIVITY_PRESETS["quiet"]["t_enter"]
    assert first_unsafe(run(HysteresisSettings(**values), [0.9, 0.1])) == 1


def test_after_a_model_error_an_all_clear_needs_its_whole_dwell_but_a_warning_keeps_its_progress():
    """Found by a reviewer: kept across a model error, a pending all-clear finished on the first good frame."""
    h = Hysteresis(HysteresisSettings(0.45, 0.6, 0.6, 1.0))
    for t in (0.0, 0.33, 0.67):
        h.update(0.1, t)
    assert h.state is Safety.UNSAFE
    h.update(0.9, 1.0)  # an all-clear begins ...
    h.hold()  # ... then the model fails for a while
    assert h.update(0.9, 5.0) is Safety.UNSAFE and h.update(0.9, 5.67) is Safety.UNSAFE
    assert h.update(0.9, 6.0) is Safety.SAFE  # a whole dwell_exit_s after the error
    h.update(0.1, 7.0)  # a warning begins ...
    h.hold()
    assert h.update(0.1, 7.67) is Safety.UNSAFE  # ... and the frame after the error finishes its dwell
