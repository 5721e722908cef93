"""Ways the aid could stop warning without a sound, each made to happen (found by probing the live path).

Each test fails on the code before its fix: the aid went quiet, or stayed in a fault for good,
or its warnings came late with nothing said.
"""

from __future__ import annotations

import threading
import time
import wave
from dataclasses import replace

import numpy as np
import pytest

from walkaid.config import parse_config
from walkaid.runtime.audio import NullSink
from walkaid.runtime.camera import CameraSource
from walkaid.runtime.clock import SystemClock, VirtualClock
from walkaid.runtime.live import run_live
from walkaid.runtime.scheduler import SchedulerSettings, Sound
from walkaid.runtime.sounds import SoundBank
from walkaid.runtime.sources import PacedSource, TimedImage

from .fakes import (CameraRig, FakeCapture, ScriptedModel, ScriptedSource, ends_with_the_fault_sound, make_loop, picture,
                    wait_until)
from .test_faults import events_of, write_config, write_video


def test_a_camera_whose_read_raises_is_a_lost_camera_not_a_crash():
    clock = VirtualClock(0.0)
    source = ScriptedSource(clock)
    read = source.read

    def flaky(not_before_s=None, timeout_s=0.0):
        if 3.0 <= clock.now() < 6.0:
            raise RuntimeError("driver fell over")
        return read(not_before_s, timeout_s)

    source.read = flaky
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=source)
    loop.start(3.0, 3 * 12)
    faults = [r for r in records if r.fault]
    assert faults[0].fault.startswith("camera lost: read failed: RuntimeError: driver fell over")
    assert faults[0].sound == "fault" and faults[0].t_s == pytest.approx(3.0)
    assert [r.sound for r in records if r.sound] == ["ready", "fault", "recovered"]  # and it came back


def test_model_output_that_is_not_three_energies_is_a_model_error():
    model = ScriptedModel([0.9])
    model.energies = None  # a broken export: p but no residual energies
    loop, records, _ = make_loop(model)
    loop.start(3.0, 6)
    assert records[0].fault.startswith("model error: TypeError") and records[0].sound == "fault"
    # two energies reach the length check (with the directional cue on, pan would raise outside the check)
    model = ScriptedModel([0.9], energies=(0.1, 0.2))
    loop, records, _ = make_loop(model, directional_cue=True)
    loop.start(3.0, 6)
    assert records[0].fault.startswith("model error: ValueError: 2 residual energies, not 3") and len(records) == 6


def test_a_model_too_slow_to_warn_in_time_is_a_fault():
    clock = VirtualClock(0.0)
    loop, records, _ = make_loop(ScriptedModel([0.9], clock=clock, work_s=1.5), clock=clock, max_decision_age_s=1.0)
    loop.start(3.0, 8)
    assert records[0].fault.startswith("too slow: the decision came 1.5 s after its frame")
    assert records[0].sound == "fault" and all(r.fault for r in records)  # for as long as it stays slow
    quick = make_loop(ScriptedModel([0.9], clock=clock, work_s=0.6), clock=clock, max_decision_age_s=1.0)
    quick[0].start(3.0, 8)
    assert not any(r.fault for r in quick[1])  # skipping ticks, but each decision is still recent


def test_a_tick_the_watchdog_caught_hanging_is_a_fault_then_recovered():
    played = []  # (sound, whether the hung step was still running)
    hanging = threading.Event()

    class Heard(NullSink):
        def play(self, samples, at_s, sound=None):
            super().play(samples, at_s, sound)
            played.append((sound, hanging.is_set()))

    model = ScriptedModel([0.9])
    step = model.step

    def hangs_once(x, state):
        if model.steps == 3:
            hanging.set()
            time.sleep(0.4)  # real time: the watchdog (0.1 s) is real time on purpose
            hanging.clear()
        return step(x, state)

    model.step = hangs_once
    loop, records, _ = make_loop(model, sink=Heard(), watchdog_s=0.1)
    loop.start(3.0, 3 * 6)
    stuck = records[3]
    assert stuck.fault.startswith("loop stuck: one step took over") and stuck.sound == "fault"
    assert [r.sound for r in records if r.sound] == ["ready", "fault", "recovered"]
    # the wearer hears the fault while the step still hangs (the watchdog's), not only once it returns (found by an audit)
    assert (Sound.FAULT, True) in played and loop.summary.faults == 1


@pytest.mark.parametrize("bad", [np.empty((0,), np.uint8), np.zeros((4,), np.uint8), "not an image"])
def test_a_malformed_camera_frame_is_a_failed_read_and_the_camera_comes_back(bad):
    rig = CameraRig()
    served = []

    class OneBadFrame(FakeCapture):
        def retrieve(self):
            if not served:
                served.append(bad)
                return True, bad
            return super().retrieve()

    source = CameraSource(0, SystemClock(), fps=200.0, reconnect_min_s=0.01,
                          opener=lambda *args: OneBadFrame(rig))
    source.open()  # its first frame is the bad one: open() waits for the next, after the reopen
    try:
        assert served and wait_until(lambda: source.read(timeout_s=0.05) is not None)
        assert source._thread.is_alive()
    finally:
        source.close()


def test_a_grabber_thread_that_died_is_started_again():
    rig = CameraRig()
    source = CameraSource(0, SystemClock(), fps=200.0, reconnect_min_s=0.01, opener=rig.opener)
    source.open()
    try:
        source._stop.set()  # the grabber ends as if it had died ...
        source._thread.join(2.0)
        source._stop.clear()  # ... while the aid still runs
        assert not source._thread.is_alive()
        assert wait_until(lambda: source.read(timeout_s=0.05) is not None)
        assert source._thread.is_alive()
    finally:
        source.close()


def test_the_frame_before_an_unreadable_one_is_still_replayed():
    def frames():
        for i in range(3):
            yield TimedImage(i, i / 3, np.full((4, 4, 3), i, np.uint8))
        raise ValueError("frame 3 is damaged")

    clock = VirtualClock(0.0)
    source = PacedSource("walk", frames, clock)
    source.open()
    got = []
    for k in range(3):
        clock.sleep_until(k / 3)
        got.append(source.read(k / 3).index)
    assert got == [0, 1, 2]  # frame 2 was read while frame 3's error was met looking ahead
    clock.sleep_until(1.0)
    with pytest.raises(ValueError, match="frame 3 is damaged"):
        source.read(1.0)


def test_repeats_keep_their_rhythm_when_frames_come_late():
    """Waiting 0-67 ms for each frame must not make the 1 s repeat slip to 1.33 s."""
    rng = np.random.default_rng(0)
    clock = VirtualClock(0.0)
    source = ScriptedSource(clock)
    read = source.read

    def late(not_before_s=None, timeout_s=0.0):
        clock.advance(float(rng.uniform(0.0, 0.067)))
        return read(not_before_s, timeout_s)

    source.read = late
    loop, records, _ = make_loop(ScriptedModel([0.1]), clock=clock, source=source,
                                 scheduler_settings=SchedulerSettings(urgent_after_s=100.0))
    loop.start(3.0, 3 * 12)
    hazards = [r.scheduled_s for r in records if r.sound == "hazard"]
    gaps = np.round(np.diff(hazards), 6)
    assert list(gaps) == [2.0, 2.0] + [1.0] * (len(gaps) - 2)  # every 2 s, then every second after 4 s


def _live_config(tmp_path, stub):
    rng = np.random.default_rng(0)
    video = write_video(tmp_path / "camera.avi", [rng.integers(0, 255, (24, 32, 3), dtype=np.uint8) for _ in range(30)], 3.0)
    config = parse_config(write_config(tmp_path).read_text())
    config.model.path, config.camera.device = str(stub), str(video)
    return config


def test_every_end_of_a_live_run_is_heard(tmp_path, stub):
    """The loop ended (here: its tick limit); the wearer hears the fault sound, for silence is not "all clear"."""
    config = _live_config(tmp_path, stub)
    assert run_live(config, max_ticks=3, clock=VirtualClock(0.0), allow_untrained=True) == 0
    assert events_of(tmp_path)[-1]["event"] == "stop"
    assert ends_with_the_fault_sound(tmp_path / "audio.wav", config.audio.volume)


def test_an_error_no_one_foresaw_stops_the_aid_with_the_fault_sound(tmp_path, stub, monkeypatch):
    from walkaid.runtime import loop as loop_module

    def broken(self, *args, **kwargs):
        raise RuntimeError("a defect in the hysteresis")

    monkeypatch.setattr(loop_module.Hysteresis, "update", broken)
    config = _live_config(tmp_path, stub)
    with pytest.raises(RuntimeError, match="a defect in the hysteresis"):
        run_live(config, max_ticks=30, clock=VirtualClock(0.0), allow_untrained=True)
    assert [e["event"] for e in events_of(tmp_path)][-2:] == ["crashed", "stop"]
    assert ends_with_the_fault_sound(tmp_path / "audio.wav", config.audio.volume)


def test_a_sounds_dir_missing_its_sounds_is_refused_at_start_with_the_fault_sound(tmp_path, stub):
    from walkaid.errors import UserError

    config = _live_config(tmp_path, stub)
    (tmp_path / "sounds").mkdir()
    config.audio.sounds_dir = str(tmp_path / "sounds")  # the caregiver's own sounds: none there
    with pytest.raises(UserError, match="fault.wav is missing; recovered.wav is missing"):
        run_live(config, max_ticks=3, clock=VirtualClock(0.0), allow_untrained=True)
    assert ends_with_the_fault_sound(tmp_path / "audio.wav", config.audio.volume)  # the shipped one


def test_a_refused_sounds_dir_is_one_line_without_promising_a_substitute(tmp_path, stub, caplog):
    """Found by an audit: run logged "making it from its signal instead" for each bad file, then refused."""
    import shutil

    from walkaid.errors import UserError
    from walkaid.resources import shipped_dir

    config = _live_config(tmp_path, stub)
    shutil.copytree(shipped_dir("sounds"), tmp_path / "sounds")
    (tmp_path / "sounds" / "hazard.wav").write_bytes(b"")
    config.audio.sounds_dir = str(tmp_path / "sounds")
    with pytest.raises(UserError, match="hazard.wav: not a whole WAV file"):
        run_live(config, max_ticks=3, clock=VirtualClock(0.0), allow_untrained=True)
    assert "making it from its signal" not in caplog.text
    assert ends_with_the_fault_sound(tmp_path / "audio.wav", config.audio.volume)


def test_a_grabber_that_raises_lets_go_of_the_camera_and_a_new_one_takes_over(monkeypatch):
    from walkaid.runtime import camera

    rig = CameraRig()
    frame, calls = camera.Frame, []

    def fails_once(*args):
        calls.append(1)
        if len(calls) == 3:  # after open() has had its first frame
            raise RuntimeError("a bug in the grabber")
        return frame(*args)

    monkeypatch.setattr(camera, "Frame", fails_once)
    captures = []

    def opener(*args):
        captures.append(rig.opener(*args))
        return captures[-1]

    source = CameraSource(0, SystemClock(), fps=200.0, reconnect_min_s=0.01, opener=opener)
    source.open()
    try:
        assert wait_until(lambda: source.read(timeout_s=0.05) is None and len(calls) >= 3)  # the grabber failed
        assert wait_until(lambda: source.read(timeout_s=0.05) is not None and len(captures) > 1)  # reopened, frames again
        assert not captures[0].opened  # the failed grabber's device was let go (a real one is busy until then)
        assert source._thread.is_alive() and not source.lost
    finally:
        source.close()


def _model_error_every(n: int, p: float, steps: int) -> ScriptedModel:
    return ScriptedModel([None if k % n == n // 2 else p for k in range(steps)])


def test_a_model_error_every_few_frames_is_one_steady_fault_not_a_stream_of_recoveries():
    """Found by a helper: an error every 8 frames (2.7 s, just over recover_after_s) gave 22 fault and 21
    "recovered" sounds a minute, each "recovered" contradicted a moment later."""
    loop, records, _ = make_loop(_model_error_every(8, 0.9, 180), recover_after_s=2.0)
    loop.start(3.0, 180)  # a minute
    sounds = [r.sound for r in records if r.sound]
    assert sounds.count("recovered") <= 1 and loop.summary.faults <= 2
    assert sounds.count("fault") >= 60 // 5 - 1  # the fault goes on being said, every fault_repeat_s
    steady = make_loop(ScriptedModel([0.9] * 10 + [None] + [0.9] * 200), recover_after_s=2.0)
    steady[0].start(3.0, 60)
    assert [r.sound for r in steady[1] if r.sound] == ["ready", "fault", "recovered"]  # one error: one recovery


def test_a_model_error_every_few_frames_does_not_hide_the_obstacle_the_other_frames_show():
    """Found by a helper: facing an obstacle, an error every 8 frames let hazard and fault sounds alternate
    and the warning never escalated; one error silenced the hazard for the fault's whole debounce."""
    loop, records, _ = make_loop(_model_error_every(8, 0.1, 90), recover_after_s=2.0)
    loop.start(3.0, 90)  # 30 s
    warnings = [r.t_s for r in records if r.sound in ("hazard", "urgent")]
    assert "urgent" in [r.sound for r in records] and "fault" in [r.sound for r in records]
    assert max(b - a for a, b in zip(warnings, warnings[1:])) <= 2.0 + 1.0  # never more than a repeat and a fault sound


def test_a_relapse_doubles_the_time_to_recover_and_a_calm_half_minute_forgives_it():
    from walkaid.runtime.faults import RELAPSE_WINDOW_S, FaultDebounce

    d = FaultDebounce(2.0)
    d.update(0.0, "model error: x")
    assert d.update(0.5, None)[0] and d.update(2.4, None)[0] and d.update(2.5, None) == (None, False)  # 2 s clean
    assert d.update(3.0, "model error: x")[1] and d.needed_clear_s == 4.0  # back within the window: a relapse
    assert d.update(4.0, None)[0] and d.update(7.9, None)[0] and d.update(8.0, None)[0] is None
    d.update(8.0 + RELAPSE_WINDOW_S + 1.0, "model error: x")
    assert d.needed_clear_s == 2.0  # long after: a new fault, not a relapse
    other = FaultDebounce(2.0)
    other.update(0.0, "camera lost: unplugged")
    other.update(0.5, None), other.update(2.5, None)
    other.update(3.0, "sound output lost: stalled")
    assert other.needed_clear_s == 2.0  # another kind of fault soon after is not a relapse of the first


@pytest.mark.parametrize("every", [3, 4])
def test_a_model_error_every_third_or_fourth_frame_still_warns_of_the_wall_and_escalates(every):
    """Found by a helper: each model error reset the hysteresis to SAFE, and the 0.6 s dwell needs three
    good frames in a row, so an error every third frame hid a wall for good (only fault sounds)."""
    from walkaid.runtime.hysteresis import HysteresisSettings

    loop, records, _ = make_loop(_model_error_every(every, 0.05, 120), recover_after_s=2.0,
                                 settings=HysteresisSettings(0.45, 0.6, 0.6, 1.0))
    loop.start(3.0, 120)  # 40 s in front of a wall
    sounds = [r.sound for r in records if r.sound]
    assert "urgent" in sounds and "fault" in sounds
    unsafe_from = next(i for i, r in enumerate(records) if r.state == "UNSAFE")
    assert all(r.state == "UNSAFE" for r in records[unsafe_from:])


@pytest.mark.parametrize("camera_fps", [2.0, 1.2])
def test_a_camera_slower_than_the_loop_escalates_on_time(camera_fps):
    """Found by a reviewer: a tick without a new frame (and no fault yet) counted as clear walking, so a
    2 fps camera in front of a wall went urgent at 12 s of UNSAFE instead of 8."""
    from walkaid.runtime.clock import VirtualClock
    from walkaid.runtime.hysteresis import HysteresisSettings

    from .fakes import TimedSource

    clock = VirtualClock(0.0)
    source = TimedSource(clock, list(np.arange(0.0, 30.0, 1 / camera_fps)))
    loop, records, _ = make_loop(ScriptedModel([0.05]), clock=clock, source=source, lost_after_s=1.0,
                                 settings=HysteresisSettings(0.45, 0.6, 0.6, 1.0))
    loop.start(3.0, 3 * 20)
    assert not any(r.fault for r in records)
    unsafe_from = next(r.t_s for r in records if r.state == "UNSAFE")
    urgent = next(r.t_s for r in records if r.sound == "urgent")
    assert urgent <= unsafe_from + SchedulerSettings().urgent_after_s + 1 / 3 + 1e-6


class _BlindAfter(ScriptedSource):
    """A camera on the loop's clock that shows a hazard, then, from ``blind_s``, ``kind`` frames with live
    sensor noise (never bit-identical, so not "frozen"): a covered lens, darkness, an overexposed sensor."""

    def __init__(self, clock, blind_s, kind):
        super().__init__(clock)
        self.blind_s, self.kind = blind_s, kind
        self.rng = np.random.default_rng(0)

    def read(self, not_before_s=None, timeout_s=0.0):
        frame = super().read(not_before_s, timeout_s)
        if frame is None or self.clock.now() < self.blind_s:
            return replace(frame, image_bgr=picture(frame.index, (256, 256, 3))) if frame is not None else None
        level = {"black": 2, "grey": 128, "white": 253}[self.kind]
        image = np.clip(level + self.rng.normal(0, 3, (256, 256, 3)), 0, 255).astype(np.uint8)
        return replace(frame, image_bgr=image)


class _SeesTexture:
    """Calls blocked (p 0.1) what has texture and traversable (p 1.0) what is uniform, as the shipped model did
    on a black, white or grey frame."""

    input_size, channels = 8, 3

    def initial_state(self):
        return None

    def step(self, image, state):
        return (0.1 if float(np.std(image)) > 10 else 1.0), state, (0.0, 0.0, 0.0)


@pytest.mark.parametrize("kind", ["black", "grey", "white"])
def test_a_camera_that_shows_nothing_holds_the_warning_then_is_a_fault(kind):
    """Found by a fault-injection audit: a covered, dark or overexposed lens read as a clear way, UNSAFE
    turned SAFE within a second and nothing was heard (the sensor's noise kept the frames from being frozen)."""
    clock = VirtualClock(0.0)
    loop, records, _ = make_loop(_SeesTexture(), clock=clock, source=_BlindAfter(clock, 3.0, kind), frozen_after_s=2.0)
    loop.start(3.0, 3 * 10)
    blind = [r for r in records if r.t_s >= 3.0 - 1e-9]
    assert all(r.p is None for r in blind)  # frames that show nothing are not inferred
    faults = [r for r in blind if r.fault]
    assert faults and faults[0].t_s == pytest.approx(5.0) and faults[0].fault.startswith("camera lost: no picture for 2.0 s")
    assert faults[0].sound == "fault" and all(r.fault for r in blind if r.t_s >= 5.0)  # from then on, a fault
    before = [r for r in records if r.t_s < 5.0 - 1e-9]
    assert all(r.state == "UNSAFE" for r in before) and [r.sound for r in before].count("hazard") == 3  # the warning held


def test_a_frame_too_small_to_show_anything_is_a_lost_camera_at_once():
    """Found by the same audit: 3 x 2 px frames mid-hazard were upscaled, inferred and read as a clear way."""
    clock = VirtualClock(0.0)
    source = ScriptedSource(clock)
    source.image = picture(0, (32, 32, 3))
    read = source.read

    def shrinking(not_before_s=None, timeout_s=0.0):
        frame = read(not_before_s, timeout_s)
        return replace(frame, image_bgr=frame.image_bgr[:2, :3]) if frame is not None and clock.now() >= 2.0 else frame

    source.read = shrinking
    loop, records, _ = make_loop(ScriptedModel([0.1]), clock=clock, source=source, min_frame_side_px=16)
    loop.start(3.0, 3 * 4)
    late = [r for r in records if r.t_s >= 2.0 - 1e-9]
    assert late[0].fault == "camera lost: a 3x2 px frame, too small to show anything (at least 16 px a side)"
    assert late[0].sound == "fault" and all(r.p is None for r in late)


def test_the_live_loop_refuses_frames_under_half_the_models_input():
    from walkaid.runtime.loop import MIN_FRAME_SIDE_PX, build_loop_parts

    config = parse_config("")
    assert build_loop_parts(config, model=ScriptedModel([0.9]), sink=NullSink())["min_frame_side_px"] == MIN_FRAME_SIDE_PX
    big = ScriptedModel([0.9])
    big.input_size = 64
    assert build_loop_parts(config, model=big, sink=NullSink())["min_frame_side_px"] == 32
    dual = parse_config("fisheye:\n  lens: dual-right\n")
    assert build_loop_parts(dual, model=big, sink=NullSink())["lens_rects"]((10, 20)) == [("dual-right", (10, 0, 10, 10))]  # where no_picture looks


def test_no_picture_looks_at_both_lenses_of_a_stereo_model():
    from walkaid.runtime.loop import build_loop_parts

    stereo = ScriptedModel([0.9])
    stereo.channels = 6  # a stereo pair (GONet+TS)
    parts = build_loop_parts(parse_config(""), model=stereo, sink=NullSink(), preprocess=lambda frame: frame)
    assert parts["lens_rects"]((10, 20)) == [("dual-left", (0, 0, 10, 10)), ("dual-right", (10, 0, 10, 10))]


def test_a_stalled_source_is_reported_with_the_real_gap_and_its_own_word():
    """Found by the audit: a decoder stalled for 5 s was "no frame from the file for 0.02 s" (its read timeout)."""
    clock = VirtualClock(0.0)
    source = ScriptedSource(clock, dark=lambda t: 1.0 <= t < 4.0)
    source.image = picture(0, (32, 32, 3))
    read = source.read

    def stalling(not_before_s=None, timeout_s=0.0):
        frame = read(not_before_s, timeout_s)
        source.problem = None if frame is not None else "the file's decoder is stalled"
        return frame

    source.read = stalling
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=source, lost_after_s=1.0)
    loop.start(3.0, 3 * 5)
    faults = [r.fault for r in records if r.fault and 1.0 <= r.t_s < 4.0]
    assert faults[0] == "camera lost: no new frame for 1.3 s (the file's decoder is stalled)"
    assert faults[-1] == "camera lost: no new frame for 3.0 s (the file's decoder is stalled)"


def test_a_covered_lens_of_a_dual_fisheye_is_seen_though_the_other_shows_a_view():
    """Found by a review: no_picture read the middle of the whole frame, which straddles both lenses of a
    side-by-side dual fisheye (fisheye.lens: dual-left), so the covered lens the model reads was still judged."""
    from walkaid.data.fisheye import lens_rect

    clock = VirtualClock(0.0)
    source = _BlindAfter(clock, 1.0, "black")
    read = source.read

    def dual(not_before_s=None, timeout_s=0.0):  # the used (left) lens as the camera gives it, the right one a view
        frame = read(not_before_s, timeout_s)
        return None if frame is None else replace(frame, image_bgr=np.concatenate([frame.image_bgr, picture(7, (256, 256, 3))], 1))

    source.read = dual
    loop, records, _ = make_loop(_SeesTexture(), clock=clock, source=source, frozen_after_s=2.0,
                                 lens_rects=lambda shape: [("dual-left", lens_rect("dual-left", shape))])
    loop.start(3.0, 3 * 4)
    assert all(r.p is None for r in records if r.t_s >= 1.0 - 1e-9)
    assert [r for r in records if r.fault][0].fault.startswith("camera lost: no picture")


def test_a_stereo_pair_with_one_lens_covered_is_no_picture():
    """Found by a review: no_picture read a stereo frame across both lenses, so one covered lens, which the
    stereo model cannot do without, passed because the other half showed a view."""
    from walkaid.data.fisheye import lens_rect

    clock = VirtualClock(0.0)
    source = _BlindAfter(clock, 1.0, "black")
    read = source.read

    def pair(not_before_s=None, timeout_s=0.0):  # the left lens a view, the right one covered from 1 s
        frame = read(not_before_s, timeout_s)
        return None if frame is None else replace(frame, image_bgr=np.concatenate([picture(7, (256, 256, 3)), frame.image_bgr], 1))

    source.read = pair
    both = lambda shape: [(lens, lens_rect(lens, shape)) for lens in ("dual-left", "dual-right")]  # noqa: E731
    loop, records, _ = make_loop(_SeesTexture(), clock=clock, source=source, frozen_after_s=2.0, lens_rects=both)
    loop.start(3.0, 3 * 4)
    assert all(r.p is None for r in records if r.t_s >= 1.0 - 1e-9)
    assert [r for r in records if r.fault][0].fault.startswith("camera lost: no picture for 2.0 s: the dual-right lens: the view is uniform")


def test_a_long_frozen_limit_does_not_hold_a_camera_that_shows_nothing_longer_than_2_s():
    """Found by a review: the hold of the last decision used camera.frozen_after_s, which may be 30 s."""
    clock = VirtualClock(0.0)
    loop, records, _ = make_loop(_SeesTexture(), clock=clock, source=_BlindAfter(clock, 1.0, "black"), frozen_after_s=10.0)
    loop.start(3.0, 3 * 5)
    assert [r for r in records if r.fault][0].t_s == pytest.approx(3.0)


def test_the_fault_sound_and_the_loops_sounds_are_one_reading_of_the_sounds(tmp_path, stub, monkeypatch):
    """The sounds were read twice at start-up (for the fault sound, then for the loop): a caregiver's file
    replaced in between gave the loop other sounds than the ones checked and announced with."""
    from walkaid.runtime import sounds as sounds_module

    banks = []
    real_init = sounds_module.SoundBank.__init__

    def counting(self, *args, **kwargs):
        banks.append(self)
        real_init(self, *args, **kwargs)

    monkeypatch.setattr(sounds_module.SoundBank, "__init__", counting)
    assert run_live(_live_config(tmp_path, stub), max_ticks=3, clock=VirtualClock(0.0), allow_untrained=True) == 0
    assert len(banks) == 1


def test_frames_that_are_no_fisheyes_view_are_in_the_event_log(tmp_path, stub):
    """The caregiver reads the event log after a walk, not the console the aid started on."""
    assert run_live(_live_config(tmp_path, stub), max_ticks=8, clock=VirtualClock(0.0), allow_untrained=True) == 0
    views = [e for e in events_of(tmp_path) if e.get("event") == "camera_view"]  # the camera: noise to its corners
    assert len(views) == 1 and views[0]["warning"].startswith("frames 32x24: ") and "wall_time" in views[0]
    assert views[0]["fault"] is True  # the line says whether the wearer heard it as a fault
    ticks = [e for e in events_of(tmp_path) if "tick" in e]  # and the wearer heard it, from the tick after the 5th frame's
    assert [bool(e["fault"]) for e in ticks] == [False] * 5 + [True] * 3 and ticks[5]["fault"].startswith("camera view")
    assert [e["sound"] for e in ticks][:6] == ["ready", None, None, None, None, "fault"]  # (looked at after its sound)
