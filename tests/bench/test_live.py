"""``walkaid bench live`` and ``bench soak``: the live loop measured; tests check what is reported, not how fast."""

import json
import math

import pytest

from walkaid.cli import main


def _quiet_config(tmp_path):
    path = tmp_path / "bench.yaml"
    path.write_text("audio:\n  backend: none\n")
    return path


def test_live_reports_latency_stages_memory_and_drift(tiny_model, tmp_path, capsys):
    argv = ["bench", "live", "--seconds", "1", "--model", str(tiny_model), "--config", str(_quiet_config(tmp_path)), "--json"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["bench"] == "live" and report["settings"]["model"] == str(tiny_model)
    results = report["results"]
    assert results["ticks"] >= 1 and "none" in results["audio"]
    assert set(results["stages_ms"]) == {"grab", "preprocess", "infer", "decide", "audio", "view"}
    assert results["stages_ms"]["view"]["n"] == results["ticks"]  # the camera-view check: timed on every tick
    assert results["drift"]["ticks"] == 3 * 3600 and results["drift"]["skipped_ticks"] == 0
    assert {"latency_ms", "tick_lateness_ms", "cpu_percent_of_one_core", "rss_mib", "peak_rss_mib"} <= set(results)


def test_live_times_a_sound_to_when_the_output_took_it_not_to_when_it_was_queued(tiny_model, tmp_path, capsys, monkeypatch):
    """Found by an audit: "capture -> sound start" stopped when the sound was queued for the audio
    worker, leaving out the hand-off and the backend's own call; and the device's output latency
    always printed 0.0 ms (read from an attribute the guarded sink does not have)."""
    import time

    from walkaid.runtime import audio, guard

    class SlowRecording(audio.RecordingSink):  # a backend that takes 40 ms to start each sound
        output_latency_s = 0.05

        def play(self, samples, at_s, sound=None):
            time.sleep(0.04)
            super().play(samples, at_s, sound)

    monkeypatch.setattr(guard, "RecordingSink", SlowRecording)
    config = tmp_path / "bench.yaml"
    config.write_text("audio:\n  backend: recording\n")
    assert main(["bench", "live", "--seconds", "2", "--model", str(tiny_model), "--config", str(config), "--json"]) == 0
    results = json.loads(capsys.readouterr().out)["results"]
    started, queued = results["latency_ms"], results["queued_latency_ms"]
    assert started["n"] == results["sounds_asked"] - results["sounds_not_started"] >= 2  # a hazard every other tick
    assert started["p50"] >= 40 > queued["p50"] and started["p50"] - queued["p50"] >= 35
    assert results["output_latency_ms"] == 50.0


def test_the_simulated_hour_sees_a_loop_that_falls_behind(monkeypatch):
    """Found by an audit: the drift figure compared the due time with itself, so it was 0 whatever the loop did."""
    from walkaid.bench.live import simulated_drift
    from walkaid.runtime.clock import VirtualClock

    assert simulated_drift(3.0, 0.05)["last_tick_error_s"] == 0.0
    on_time = VirtualClock.sleep_until

    def late(self, deadline_s, interrupt=None):  # every sleep ends 0.1 s late
        on_time(self, deadline_s + 0.1, interrupt)

    monkeypatch.setattr(VirtualClock, "sleep_until", late)
    drift = simulated_drift(3.0, 0.05)
    assert drift["last_tick_error_s"] > 0.099 and drift["ticks"] + drift["skipped_ticks"] == drift["due_ticks"]


def test_live_cuts_the_models_view_as_walkaid_run_does():
    """Found by an audit: the wrapper that alternates p hid the model file's metadata, so bench live
    timed the whole lens for a model of the 70-degree view."""
    from types import SimpleNamespace

    from walkaid.bench.live import AlternatingProbability

    import numpy as np

    from walkaid.runtime.audio import NullSink
    from walkaid.config import WalkaidConfig
    from walkaid.runtime.loop import build_loop_parts, make_preprocess

    view = {"fov_deg": 70.0, "pitch_deg": 20.0}
    model = SimpleNamespace(input_size=16, channels=3, path="m.pt", info=SimpleNamespace(view=view, metadata={}))
    config = WalkaidConfig()
    preprocess = build_loop_parts(config, model=AlternatingProbability(model), sink=NullSink())["preprocess"]
    frame = np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    assert np.array_equal(preprocess(frame), make_preprocess(config.fisheye, 16, view=view)(frame))  # the 70-degree view
    assert not np.array_equal(preprocess(frame), make_preprocess(config.fisheye, 16)(frame))  # not the whole lens


def test_live_refuses_a_model_it_cannot_find(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "live", "--model", "models/none.pt"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("walkaid:")]
    assert len(err) == 1 and "models/none.pt: no such model file" in err[0]


def test_a_short_soak_logs_both_stalls_as_faults(tiny_model, tmp_path, capsys):
    """`walkaid bench soak` for 12 s (the 30-minute run's figures are in the README)."""
    config = tmp_path / "soak.yaml"
    config.write_text("camera:\n  width_px: 320\n  height_px: 160\n")
    assert main(["bench", "soak", "--minutes", "0.2", "--model", str(tiny_model), "--config", str(config), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    results = report["results"]
    assert report["bench"] == "soak" and report["settings"]["minutes"] == 0.2
    assert results["stalls_injected"] == 2 and results["stalls_logged"] == 2  # each stall is an audio_stall event
    # ... and a fault: one that began during it, or, in so short a run, the first stall's still sounding
    assert [d is not None and math.isfinite(d) or already
            for d, already in zip(results["first_sound_fault_s"], results["stall_began_in_sound_fault"])] == [True, True]
    assert results["first_sound_fault_s"][0] is not None and results["stall_began_in_sound_fault"][0] is False
    assert {"on_time_fraction", "lateness_ms", "rss_start_mib", "rss_end_mib", "camera_reconnects"} <= set(results)
    # the fault episodes that ended while SAFE, each answered by "recovered" or cut off (tests/bench/test_soak.py)
    assert {"fault_episodes_ended_safe", "ended_safe_then_cut_off"} <= set(results) and results["ended_safe_unanswered"] >= 0
    assert 0 <= results["ended_safe_then_recovered"] <= results["recovered_sounds"]


def test_the_synthetic_cameras_show_a_picture_at_every_size():
    """Found by a review: their frames were pure noise, which averages to a uniform grey at 2560 x 1280 and
    above: the loop took them for a covered lens, judged no frame, and bench live timed a loop doing nothing."""
    from walkaid.bench.live import synthetic_frames
    from walkaid.runtime.faults import no_picture

    for width, height in [(32, 24), (640, 480), (1920, 960), (3840, 1920)]:
        frames = synthetic_frames(width, height, 2)
        assert frames[0].shape == (height, width, 3) and not (frames[0] == frames[1]).all()
        assert all(no_picture(f) is None for f in frames)


@pytest.mark.parametrize("lens, layout", [("single", "mono"), ("dual-left", "mono"), ("dual-left", "stereo-sbs")])
def test_the_benches_camera_shows_the_configured_fisheyes_view(lens, layout):
    """The loop warns of frames lit outside the fisheye circle (another camera than the config's): the benches'
    test card, pure noise to its corners, drew that warning in every `walkaid bench live`."""
    from walkaid.bench.live import synthetic_frames
    from walkaid.config import FisheyeConfig
    from walkaid.data.fisheye import surround_lit_share, surround_words
    from walkaid.runtime.faults import no_picture

    fisheye = FisheyeConfig(lens=lens)
    frames = synthetic_frames(1920, 960, 2, fisheye=fisheye, layout=layout)

    def words(frames):
        return surround_words([surround_lit_share(f, fisheye, layout) for f in frames], fisheye, layout)

    assert words(frames) is None and all(no_picture(f) is None for f in frames)
    assert words(synthetic_frames(1920, 960, 2)) is not None
