"""The directional-cue study: scoring pans against the truth's side, on scripted walks."""

import numpy as np

from tests.data.helpers import fisheye_frame
from walkaid.cli import main
from walkaid.config import WalkaidConfig
from walkaid.data.walk import TruthRow, WalkMeta
from walkaid.data.walk_writer import WalkWriter
from walkaid.replay.pan import format_measurement, measure_pan, pan_points_to, score_pans


def test_scoring_uses_the_truth_bearing_convention():
    # truth.csv: bearing > 0 = hazard on the LEFT, so pan < 0 is right
    assert pan_points_to(-0.5, 30.0) is True
    assert pan_points_to(0.5, 30.0) is False
    assert pan_points_to(0.5, -30.0) is True
    assert pan_points_to(0.5, 3.0) is None  # straight ahead: not scored
    assert pan_points_to(0.5, float("nan")) is None
    result = score_pans([(-0.5, 30.0), (0.4, -20.0), (0.3, 25.0), (0.9, 0.0), (-0.2, 45.0)])
    assert (result.hazard_sounds, result.correct) == (4, 3)
    assert result.accuracy == 0.75 and not result.recommend_on
    mixed = score_pans([(-0.5, 30.0)] * 2 + [(0.5, -30.0)] * 2 + [(0.5, 30.0)])  # 4 of 5 right, 3 on the left
    assert mixed.accuracy == 0.8 and mixed.constant_accuracy == 0.6 and mixed.recommend_on  # 80% is enough
    one_side = score_pans([(-0.5, 30.0)] * 4 + [(0.5, 30.0)])  # 80% right, but every hazard on the left
    assert one_side.accuracy == 0.8 and one_side.constant_accuracy == 1.0 and not one_side.recommend_on  # "always left": 100%
    assert "always left 100.0%, always right 0.0%" in format_measurement(one_side)


def _walk_with_truth(path, bearing_deg):
    with WalkWriter(path, WalkMeta(fps=3.0, width_px=16, height_px=16), video="png") as writer:
        for i in range(9):
            hazard = i >= 3
            writer.add(fisheye_frame(16, 16, 20 * i, np.random.default_rng(i)), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0,
                       truth=TruthRow(traversable=not hazard, hazard_id="h1" if hazard else None,
                                      hazard_type="wall" if hazard else None, hazard_distance_m=2.0 if hazard else None,
                                      hazard_bearing_deg=bearing_deg if hazard else None))
    return path


class SideModel:
    """Unsafe from frame 3 on, with the residual on one side."""

    input_size, channels = 16, 3

    def __init__(self, energies):
        self.energies, self.steps = energies, 0

    def initial_state(self):
        return None

    def step(self, x, state):
        self.steps += 1
        return (0.9 if self.steps <= 3 else 0.05), state, self.energies


def test_measure_pan_pairs_hazard_sounds_with_the_truth_side(tmp_path):
    config = WalkaidConfig()
    config.hysteresis.dwell_enter_s = 0.0
    config.audio.hazard_repeat_s = 1.0
    left_walk = _walk_with_truth(tmp_path / "left", bearing_deg=30.0)  # hazard on the walker's left
    right = measure_pan([str(left_walk)], config, model=SideModel((0.0, 0.1, 1.0)))  # residual on the right
    left = measure_pan([str(left_walk)], config, model=SideModel((1.0, 0.1, 0.0)))
    assert left.hazard_sounds == right.hazard_sounds >= 2
    assert left.accuracy == 1.0 and not left.recommend_on  # every hazard on the left: "always left" does as well
    assert right.accuracy == 0.0 and not right.recommend_on
    ahead = measure_pan([str(_walk_with_truth(tmp_path / "ahead", bearing_deg=0.0))], config, model=SideModel((1.0, 0.1, 0.0)))
    assert ahead.hazard_sounds == 0  # straight ahead has no side to score


def test_tune_pan_prints_the_verdict_and_refuses_walks_without_truth(tmp_path, tiny_model, capsys, monkeypatch):
    """With the residual on the right of a hazard on the left, every pan is wrong: the verdict is "leave it off"."""
    from walkaid.runtime import model as runtime_model

    walk = _walk_with_truth(tmp_path / "left", bearing_deg=30.0)
    config = tmp_path / "pan.yaml"
    config.write_text("hysteresis:\n  dwell_enter_s: 0.0\naudio:\n  hazard_repeat_s: 1.0\n")
    with monkeypatch.context() as patch:  # the scripted model instead of the tiny one, which sounds no hazard
        patch.setattr(runtime_model, "load_model", lambda path, threads=1: SideModel((0.0, 0.1, 1.0)))
        assert main(["tune-pan", "--walks", str(walk), "--config", str(config), "--model", str(tiny_model)]) == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith("1 walk(s), ") and "hazard sounds with an off-centre hazard" in out
    assert "to the hazard's side 0.0% of the time" in out and out.endswith(": leave it off (audio.directional_cue)")
    with WalkWriter(tmp_path / "plain", WalkMeta(fps=3.0, width_px=16, height_px=16), video="png") as writer:
        for i in range(3):
            writer.add(fisheye_frame(16, 16, 20 * i, np.random.default_rng(i)), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    assert main(["tune-pan", "--walks", str(tmp_path / "plain"), "--model", str(tiny_model)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no truth.csv" in err[0]
    # a caregiver's hazards.csv says when something was in the way, not on which side (found by a README
    # walk-through: its bearing of 0 read as "no off-centre hazard", though 16 hazard sounds played)
    (tmp_path / "plain" / "hazards.csv").write_text("start_s,end_s,what\n0,0.6,bin\n")
    assert main(["tune-pan", "--walks", str(tmp_path / "plain"), "--model", str(tiny_model)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a hazards.csv, which says when, not where" in err[0]


def test_tune_pan_checks_its_walks_before_the_model_loads_and_scores_each_once(tmp_path, capsys, monkeypatch):
    walk = _walk_with_truth(tmp_path / "left", bearing_deg=30.0)

    def no_model(*args, **kwargs):
        raise AssertionError("the model was loaded before the walks were checked")

    monkeypatch.setattr("walkaid.runtime.model.load_model", no_model)
    assert main(["tune-pan", "--walks", str(walk), f"{walk}/"]) == 2  # was "2 walk(s)", its sounds counted twice
    assert capsys.readouterr().err.strip().splitlines() == [
        f"walkaid: error: --walks: {walk}/ is listed twice (as {walk}); each walk is scored once"]
    assert main(["tune-pan", "--walks", str(walk), str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"walkaid: error: {tmp_path / 'missing'}: no such walk folder"]
