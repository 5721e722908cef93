"""walkaid tune: the sweep runs the live loop on recorded p(t) and recommends what the walks support."""

from __future__ import annotations

import csv
import math
import re

import numpy as np
import pytest

from walkaid.cli import main
from walkaid.config import WalkaidConfig
from walkaid.replay import tune
from walkaid.runtime.hysteresis import HysteresisSettings

from .helpers import FPS, in_circle, scripted_truth, truth_array, write_scripted_walk


def _parts():
    return tune.recorded_parts(WalkaidConfig())


def scripted_trace() -> tune.Trace:
    """Hazard a reaches 1 m at frame 44; p sits at 0.5 from frame 36 (2.7 s before), and dips
    to 0.5 for two frames (0.33 s) of free walking at frame 100."""
    n = 150
    p = np.full(n, 0.9)
    p[36:46] = 0.5
    p[100:102] = 0.5
    truth = truth_array(scripted_truth(n, [("a", 30, 45)]))
    return tune.Trace("scripted", np.arange(n), np.arange(n) / FPS, p, truth, 0.0)


def test_recommends_no_misses_with_the_fewest_false_alarms():
    trace = scripted_trace()
    config = WalkaidConfig()
    scores = [tune.score(c, [trace], config, _parts()) for c in tune.candidates()]
    by_preset = {s.candidate.preset: s for s in scores if s.candidate.preset}
    assert by_preset["standard"].missed == 1  # t_enter 0.45: p = 0.5 is not low enough
    assert by_preset["sensitive"].missed == 0 and by_preset["sensitive"].false_alarms == 1  # dwell 0.3 s: the dip

    best, met = tune.recommend(scores, max_missed=0)
    s = best.candidate.settings
    assert met and best.missed == 0 and best.false_alarms == 0
    assert s.t_enter > 0.5 and s.dwell_enter_s == 0.6  # long enough to skip the dip, the earliest that does
    warn_frame = 36 + math.ceil(0.6 * FPS - 1e-9)  # the first 3 Hz tick 0.6 s after p fell
    assert best.lead_s_median == pytest.approx((44 - warn_frame) / FPS)


def test_the_sweep_reproduces_the_replay(tmp_path, tiny_model, sim_walk):
    """The recorded-p loop decides exactly as the replay with the network did."""
    from walkaid.replay.replay import run_replay
    from walkaid.runtime.model import load_model

    config = WalkaidConfig()
    trace = tune.record_trace(sim_walk, config, load_model(tiny_model), str(tiny_model))
    ticks = tune.simulate_ticks(trace, config, HysteresisSettings.from_config(config.hysteresis), _parts())
    run_replay(sim_walk, tmp_path / "out", config, model_path=str(tiny_model), video=False, report=False, progress=False)
    with open(tmp_path / "out" / "timeline.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["frame"]) for r in rows] == ticks["frame"].tolist()
    assert [r["state"] == "UNSAFE" for r in rows] == ticks["unsafe"].tolist()
    assert np.allclose([float(r["p"]) for r in rows], ticks["p"], atol=1e-6)
    # and the second time p(t) comes from the cache
    again = tune.record_trace(sim_walk, config, None, str(tiny_model))
    assert np.array_equal(again.p, trace.p)


def test_frames_that_show_nothing_are_held_in_the_sweep_as_the_live_loop_holds_them(tmp_path, tiny_model, caplog):
    """Found by an interruption audit: a frame the live loop did not infer (a covered lens) was recorded as a
    model error, so tune and the benchmarks scored an immediate fault the wearer would not have heard (and logged a
    traceback per frame); replay held the last decision, and faulted only after 2 s of it."""
    from walkaid.data.walk import CameraModel, WalkMeta
    from walkaid.data.walk_writer import WalkWriter
    from walkaid.replay.recorded import FROZEN, NOT_INFERRED
    from walkaid.replay.replay import run_replay
    from walkaid.runtime.model import load_model

    truth, rng = scripted_truth(45, [("a", 6, 21)]), np.random.default_rng(0)
    blank = set(range(12, 15)) | set(range(26, 36))  # 1 s held, then 3.3 s: the camera is lost after 2 s of it
    meta = WalkMeta(fps=FPS, width_px=32, height_px=32, camera=CameraModel(), source="test", building="t")
    with WalkWriter(tmp_path / "walk", meta, video="png") as writer:
        for i, row in enumerate(truth):
            image = np.zeros((32, 32, 3), np.uint8) if i in blank else in_circle(rng.integers(0, 255, (32, 32, 3), dtype=np.uint8))
            writer.add(image, t_s=i / FPS, speed_mps=1.0, yaw_rate_rps=0.0, truth=row)
    config = WalkaidConfig()
    run_replay(tmp_path / "walk", tmp_path / "out", config, model_path=str(tiny_model), video=False, report=False, progress=False)
    with open(tmp_path / "out" / "timeline.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["p"] == "" for r in rows] == [i in blank for i in range(45)] and {r["fault"][:11] for r in rows} == {"", "camera lost"}
    caplog.clear()
    trace = tune.record_trace(tmp_path / "walk", config, load_model(tiny_model), str(tiny_model), use_cache=False)
    assert [p in (NOT_INFERRED, FROZEN) for p in trace.p] == [i in blank for i in range(45)]
    ticks = tune.simulate_ticks(trace, config, HysteresisSettings.from_config(config.hysteresis), _parts())
    assert "model error" not in caplog.text
    assert [r["state"] == "UNSAFE" for r in rows] == ticks["unsafe"].tolist()
    assert np.allclose([float(r["p"] or "nan") for r in rows], ticks["p"], atol=1e-6, equal_nan=True)
    # the references are held at the same frames: the always-UNSAFE floor raises no fault of its own there
    references = tune.reference_scores([trace], config, HysteresisSettings.from_config(config.hysteresis))
    assert references and "model error" not in caplog.text


def test_the_references_are_held_where_the_model_was_in_replay_and_in_tune(tmp_path, tiny_model):
    """Found by a review: nothing tested that the ceiling and the floors meet the camera's blank frames as the
    model did; a lens covered for the whole approach hides the hazard from the truth as p, too."""
    from walkaid.data.walk import CameraModel, WalkMeta
    from walkaid.data.walk_writer import WalkWriter
    from walkaid.replay.replay import run_replay
    from walkaid.runtime.model import load_model

    truth, rng = scripted_truth(45, [("a", 6, 21)]), np.random.default_rng(0)
    meta = WalkMeta(fps=FPS, width_px=32, height_px=32, camera=CameraModel(), source="test", building="t")
    with WalkWriter(tmp_path / "walk", meta, video="png") as writer:
        for i, row in enumerate(truth):
            image = np.zeros((32, 32, 3), np.uint8) if 5 <= i < 23 else rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)
            writer.add(image, t_s=i / FPS, speed_mps=1.0, yaw_rate_rps=0.0, truth=row)
    config = WalkaidConfig()
    summary = run_replay(tmp_path / "walk", tmp_path / "out", config, model_path=str(tiny_model), video=False,
                         report=False, progress=False)
    oracle = summary["references"]["oracle"]
    assert (oracle["hazards_scored"], oracle["hazards_warned"]) == (1, 0)
    trace = tune.record_trace(tmp_path / "walk", config, load_model(tiny_model), str(tiny_model), use_cache=False)
    oracle = tune.reference_scores([trace], config, HysteresisSettings.from_config(config.hysteresis))["oracle"]
    assert (oracle["hazards_scored"], oracle["hazards_warned"]) == (1, 0)


def test_the_sweep_holds_frozen_blank_tiny_and_refused_frames_tick_by_tick_as_the_live_loop_did():
    """Found by two reviews: a frozen camera is a problem at once live (after frozen_after_s of identical frames),
    while the sweep, handed a dark picture for it, began a no-picture timer of its own and stayed UNSAFE 2 s longer;
    then a tick without a frame beside frozen ones saw another gap in each loop; a frame refused by a setting
    was a model error in the sweep."""
    from walkaid.errors import UserError
    from walkaid.replay.recorded import HELD_P, recorded_p
    from walkaid.runtime.audio import NullSink
    from walkaid.runtime.clock import VirtualClock
    from walkaid.runtime.loop import Loop, build_loop_parts
    from walkaid.runtime.sources import PacedSource, TimedImage

    class PixelModel:  # p is written in the frame's first pixel; 1 there is a setting that does not fit
        input_size, channels = 32, 3

        def initial_state(self):
            return None

        def step(self, image, state):
            if image[0, 0, 0] == 1:
                raise UserError("the fisheye centre lies outside the picture")
            return image[0, 0, 0] / 255, state, (0.0, 0.0, 0.0)

    def picture(p: int, rng) -> np.ndarray:
        image = rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)
        image[0, 0, 0] = p
        return image

    def both_loops(frames: list) -> tuple[list, list]:
        """The live loop's records over ``frames``, and the recorded loop's over the trace they leave."""
        config, clock = WalkaidConfig(), VirtualClock(0.0)
        source, live = PacedSource("frames", lambda: frames, clock), []
        loop = Loop(source=source, clock=clock, observers=[live.append],
                    **build_loop_parts(config, model=PixelModel(), preprocess=lambda image: image, sink=NullSink()))
        source.open()
        loop.start(config.rate.inference_hz)
        seen = [r for r in live if r.frame_index is not None]
        trace = tune.Trace("t", np.array([r.frame_index for r in seen]), np.array([r.source_t_s for r in seen]),
                           np.array([recorded_p(r) for r in seen]), None, 0.0)
        recorded = []
        tune.simulate_ticks(trace, config, HysteresisSettings.from_config(config.hysteresis), _parts(), observers=[recorded.append])
        return live, recorded

    def same(live: list, recorded: list) -> None:
        assert [r.state for r in recorded] == [r.state for r in live]
        assert [r.frame_index for r in recorded] == [r.frame_index for r in live]
        assert [(r.fault or "").split(":")[0] for r in recorded] == [(r.fault or "").split(":")[0] for r in live]
        assert [r.sound for r in recorded] == [r.sound for r in live]
        assert np.allclose([np.nan if r.p is None else r.p for r in recorded], [np.nan if r.p is None else r.p for r in live],
                           equal_nan=True)

    rng = np.random.default_rng(0)
    frozen = picture(25, rng)  # a hazard ahead when the camera froze
    frames = []
    for i in range(100):
        image = picture(1 if i == 0 else 25 if 8 <= i < 20 or 40 <= i < 46 or 66 <= i < 80 else 230, rng)
        if 12 <= i < 15 or 26 <= i < 38:
            image = np.zeros((32, 32, 3), np.uint8)  # a covered lens: briefly, then long enough to be lost
        elif 46 <= i < 62:
            image = frozen
        elif i in (70, 85):
            image = image[:8, :8]  # too small to show anything
        if i not in (63, 90, 91):  # frames the camera dropped: ticks without a frame
            frames.append(TimedImage(i, i / FPS, image))
    live, recorded = both_loops(frames)
    assert {r.held for r in live} == {None, *HELD_P}  # every way of holding a frame is met
    assert any(r.frame_index is None for r in live) and any(r.fault and "frozen" in r.fault for r in live)
    same(live, recorded)
    # the second review's case: a frame dropped just after a frozen stretch, a hazard, then a tiny frame
    frames = [TimedImage(i, i / FPS, frozen if 6 <= i < 14 else picture(25 if 15 <= i < 24 else 230, rng)[: 8 if i == 21 else 32])
              for i in range(30) if i != 14]
    same(*both_loops(frames))


def test_cli_writes_a_snippet_that_config_check_accepts(tmp_path, tiny_model, capsys):
    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(36, [("a", 6, 21)]))
    snippet = tmp_path / "tuned.yaml"
    (tmp_path / "tuned.yaml.tmp").write_text("mine")  # tune once wrote its snippet there first, then renamed it
    assert main(["tune", "--walks", str(walk), "--model", str(tiny_model), "--out", str(snippet)]) == 0
    assert (tmp_path / "tuned.yaml.tmp").read_text() == "mine"
    printed = capsys.readouterr().out
    assert "recommended" in printed and "standard" in printed  # the table shows the presets
    # the ceiling and the floors beside it, their leads too: always UNSAFE's is the longest there is, the truth loses the dwell
    oracle = re.search(r"oracle \(truth as p\): 0 of 1 missed, median lead (\d+\.\d) s, 0\.0 false alarms", printed)
    always = re.search(r"always UNSAFE \(p = 0\): 0 of 1 missed, median lead (\d+\.\d) s", printed)
    assert oracle and always and float(always[1]) >= float(oracle[1])
    assert "always UNSAFE (p = 0): 0 of 1 missed" in printed and "never UNSAFE (p = 1): 1 of 1 missed" in printed
    assert "% of it UNSAFE." in snippet.read_text()
    assert snippet.read_text().count("hysteresis:") == 1
    assert (tmp_path / "tuned.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["config", "check", str(snippet)]) == 0
    assert "OK" in capsys.readouterr().out
    assert main(["tune", "--walks", str(walk), "--model", str(tiny_model), "--out", str(snippet)]) == 2  # no overwrite


def test_a_plot_or_snippet_that_cannot_be_written_leaves_neither(tmp_path, tiny_model, capsys, monkeypatch):
    """Found by an audit: on a full disk the snippet was written, then the plot failed, and the same command
    again was refused for the snippet it had left."""
    import walkaid.replay.tune as tune

    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(36, [("a", 6, 21)]))
    snippet = tmp_path / "tuned.yaml"
    argv = ["tune", "--walks", str(walk), "--model", str(tiny_model), "--out", str(snippet)]

    def full(path, *args):
        raise OSError(28, "No space left on device")

    for name in ("plot_tradeoff", "atomic_write_text"):
        with monkeypatch.context() as m:
            m.setattr(tune, name, full)
            assert main(argv) == 2
        assert "No space left on device" in capsys.readouterr().err
        assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(("tuned", ".tuned"))], name
    assert main(argv) == 0 and snippet.is_file() and snippet.with_suffix(".png").is_file()


def test_walls_are_shown_apart_and_a_walk_of_walls_alone_is_refused_saying_so(tmp_path, tiny_model, capsys):
    """Found by a caregiver's walk-through: tune dropped walls without a word ("no hazard ... approached")."""
    n = 150
    truth = truth_array(scripted_truth(n, [("a", 30, 45)])[:60] + scripted_truth(n, [("w", 90, 105)], kind="dead_end")[60:])
    p = np.full(n, 0.9)
    p[36:46] = 0.1  # the box is seen; the wall is not
    trace = tune.Trace("scripted", np.arange(n), np.arange(n) / FPS, p, truth, 0.0)
    standard = next(c for c in tune.candidates() if c.preset == "standard")
    s = tune.score(standard, [trace], WalkaidConfig(), _parts())
    assert (s.hazards, s.missed, s.walls, s.walls_missed) == (1, 0, 1, 1)
    assert "walls missed" in tune.format_table([s], s).splitlines()[0] and "1/1" in tune.format_table([s], s)
    walls = write_scripted_walk(tmp_path / "walls", scripted_truth(36, [("w", 6, 21)], kind="dead_end"))
    assert main(["tune", "--walks", str(walls), "--model", str(tiny_model), "--out", str(tmp_path / "t.yaml")]) == 2
    err = capsys.readouterr().err
    assert "no hazard the walker approached to within 1 m" in err and "1 wall(s) met head-on, which are scored apart" in err


def test_walks_without_clear_walking_are_refused_and_little_of_it_is_said(tmp_path, tiny_model, capsys):
    """Found by a review: with no clear walking every false-alarm rate is NaN, which tune read as quiet, and it
    recommended the setting that alarms most (the longest lead) without a word."""
    busy = write_scripted_walk(tmp_path / "busy", scripted_truth(40, [("a", 0, 20), ("b", 21, 39)]))
    out = tmp_path / "t.yaml"
    assert main(["tune", "--walks", str(busy), "--model", str(tiny_model), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the walks have no clear walking" in err[0] and "add a walk" in err[0], err
    assert not out.exists() and not out.with_suffix(".png").exists()
    short = write_scripted_walk(tmp_path / "short", scripted_truth(60, [("a", 10, 30)]))
    assert main(["tune", "--walks", str(short), "--model", str(tiny_model), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert re.search(r"NOTE: only 0\.\d min of clear walking: one false alarm is \d+\.\d per 10 min", printed), printed
    assert "NOTE: only 0." in out.read_text()  # the snippet says it too


@pytest.mark.parametrize("max_false_alarms", [None, 1.0])
def test_a_setting_whose_false_alarms_could_not_be_counted_is_not_taken_for_quiet(max_false_alarms):
    """The same review: a NaN rate (no clear walking long enough for that setting's exit dwell) ranked as 0."""
    quiet = tune.Candidate(HysteresisSettings(0.45, 0.6, 0.6, 1.0))
    uncounted = tune.Candidate(HysteresisSettings(0.7, 0.9, 0.0, 2.0))
    scores = [tune.Score(quiet, 2, 0, 0, 60.0, [1.0]), tune.Score(uncounted, 2, 0, 0, 0.0, [3.0])]
    best, met = tune.recommend(scores, 0, max_false_alarms)
    assert (best.candidate, met) == (quiet, True)
    assert tune.few_clear_note(scores[1]).startswith("NOTE: no clear walking is long enough")


def test_a_recommendation_that_keeps_the_aid_unsafe_through_clear_walking_says_so():
    """Found by the same walk-through: tune recommended a setting 51% UNSAFE on clear walking without a word."""
    noisy = tune.Score(tune.candidates()[0], 1, 0, 3, 600.0, [2.0], clear_unsafe_s=305.0)
    assert tune.noisy_note(noisy).startswith("NOTE: even this setting spends 51% of the clear walking UNSAFE")
    assert "# NOTE: even this setting" in tune.snippet_text(noisy, True, 0, ["w"], "m.pt")
    assert tune.noisy_note(tune.Score(tune.candidates()[0], 1, 0, 0, 600.0, [2.0], clear_unsafe_s=30.0)) is None
    # the way out it names is not the option already given (found by a README walk-through)
    assert tune.noisy_note(noisy).endswith("(`walkaid adapt`) may, or --max-false-alarms trades missed hazards for quiet")
    given = tune.notes(noisy, False, 0, 1.0)
    assert given[-1].endswith("(`walkaid adapt`) may") and "--max-false-alarms" not in given[-1]


def test_with_a_false_alarm_target_it_warns_most_among_the_quiet_settings():
    trace = scripted_trace()
    config = WalkaidConfig()
    scores = [tune.score(c, [trace], config, _parts()) for c in tune.candidates()]
    best, met = tune.recommend(scores, max_missed=0, max_false_alarms=0.0)
    assert met and best.missed == 0 and best.false_alarms == 0
    assert best.clear_time_unsafe_fraction <= tune.QUIET_UNSAFE_FRACTION
    # A limit no setting can meet recommends the quietest and says so.
    loud = [tune.Score(s.candidate, s.hazards, s.missed, s.false_alarms + 5, s.clear_walking_s, s.leads_s, s.clear_unsafe_s)
            for s in scores]
    quietest, met = tune.recommend(loud, max_missed=0, max_false_alarms=0.0)
    assert not met and quietest.false_alarms == min(s.false_alarms for s in loud)
    why = tune.quiet_shortfall(quietest, 0.0)  # both limits named, with the quietest's figures
    assert why.startswith("no setting stays under 0 false alarms per 10 min with at most 10% of clear walking UNSAFE")
    assert f"the quietest has {quietest.false_alarms_per_10min:.1f} false alarms per 10 min" in why


def test_without_model_it_tunes_the_shipped_one_from_any_folder(tmp_path, monkeypatch, capsys):
    """The default model.path (models/gonet-t.fp32.pt) is found from anywhere, and keys the cache by that file."""
    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(36, [("a", 6, 21)]))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["tune", "--walks", str(walk), "--out", "tuned.yaml"]) == 0
    assert "# Model: models/gonet-t.fp32.pt" in (elsewhere / "tuned.yaml").read_text()  # as the config names it


def test_an_out_that_is_a_folder_or_would_replace_a_plot_is_refused(tmp_path, tiny_model, capsys):
    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(36, [("a", 6, 21)]))
    (tmp_path / "folder.yaml").mkdir()
    assert main(["tune", "--walks", str(walk), "--model", str(tiny_model), "--out", str(tmp_path / "folder.yaml"),
                 "--force"]) == 2
    assert "is a folder; the snippet is one file" in capsys.readouterr().err
    (tmp_path / "tuned.png").write_bytes(b"someone's plot")
    assert main(["tune", "--walks", str(walk), "--model", str(tiny_model), "--out", str(tmp_path / "tuned.yaml")]) == 2
    plot = tmp_path / "tuned.png"
    assert f"its plot {plot}: already exists (nothing is written over; use --force" in capsys.readouterr().err
    assert (tmp_path / "tuned.png").read_bytes() == b"someone's plot" and not (tmp_path / "tuned.yaml").exists()



def test_walks_are_checked_before_the_model_loads_and_each_is_scored_once(tmp_path, capsys, monkeypatch):
    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(36, [("a", 6, 21)]))

    def no_model(*args, **kwargs):
        raise AssertionError("the model was loaded before the walks were checked")

    monkeypatch.setattr("walkaid.runtime.model.load_model", no_model)
    snippet = tmp_path / "tuned.yaml"
    assert main(["tune", "--walks", str(walk), f"{walk}/", "--out", str(snippet)]) == 2  # twice: its hazards counted twice
    assert capsys.readouterr().err.strip().splitlines() == [
        f"walkaid: error: --walks: {walk}/ is listed twice (as {walk}); each walk is scored once"]
    assert main(["tune", "--walks", str(walk), str(tmp_path / "missing"), "--out", str(snippet)]) == 2
    assert (f"{tmp_path / 'missing'}: no such file or folder (allowed: a recorded walk folder holding a truth.csv "
            "(walkaid simulate) or a caregiver's hazards.csv") in capsys.readouterr().err  # tune's own list, not replay's
    assert not snippet.exists()


def test_the_snippet_never_replaces_the_config_it_was_tuned_with(tmp_path, tiny_model, capsys):
    """--out my.yaml --config my.yaml --force replaced a whole config with its 15-line hysteresis snippet."""
    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(36, [("a", 6, 21)]))
    config = tmp_path / "my.yaml"
    config.write_text("rate:\n  inference_hz: 3.0\n")
    assert main(["tune", "--walks", str(walk), "--model", str(tiny_model), "--config", str(config),
                 "--out", str(config), "--force"]) == 2
    assert "that is the --config being read" in capsys.readouterr().err
    assert config.read_text() == "rate:\n  inference_hz: 3.0\n"


@pytest.mark.parametrize("missed", ["0", "1"])
def test_max_missed_and_max_false_alarms_are_refused_together_even_at_the_default(tmp_path, capsys, missed):
    """Found by a helper: "--max-missed 0" equals the old default, so argparse let it pass beside --max-false-alarms."""
    with pytest.raises(SystemExit) as exit_info:
        main(["tune", "--walks", str(tmp_path), "--out", str(tmp_path / "s.yaml"), "--max-missed", missed, "--max-false-alarms", "1"])
    assert exit_info.value.code == 2
    assert "not allowed with argument --max-missed" in capsys.readouterr().err


def test_a_recorded_p_is_not_reused_by_another_loop_or_fault_rule(tmp_path, tiny_model):
    """Found by a review: the cache key of tune's p(t) named the walk, model and config but not the loop's code,
    so p recorded before a change of what the loop judges (frames that show nothing) was reused after it."""
    from pathlib import Path

    import walkaid

    walk = write_scripted_walk(tmp_path / "walk", scripted_truth(30, [("box", 10, 20)]))
    replay_input = tune.open_scored_walk(walk)
    package = Path(walkaid.__file__).parent
    assert all((package / source).is_file() for source in tune.TRACE_CODE)
    key = tune._trace_key(replay_input, WalkaidConfig(), str(tiny_model))
    other = WalkaidConfig()
    other.camera.frozen_after_s = 5.0
    assert tune._trace_key(replay_input, other, str(tiny_model)) != key
    assert tune._trace_key(replay_input, WalkaidConfig(), str(tiny_model)) == key
