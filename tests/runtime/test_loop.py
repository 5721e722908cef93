"""The loop with fake hardware and a virtual clock: schedule, faults, recovery, records."""

import random

import cv2
import numpy as np
import pytest

from walkaid.bench.live import simulated_drift
from walkaid.runtime.clock import VirtualClock
from walkaid.runtime.hysteresis import HysteresisSettings
from walkaid.runtime.audio import NullSink
from walkaid.runtime.loop import Watchdog

from .fakes import ScriptedModel, ScriptedSource, make_loop, wait_until


def sounds(records):
    return [(round(r.t_s - records[0].scheduled_s, 3), r.sound) for r in records if r.sound]


def test_ticks_on_absolute_times_and_records_each_stage():
    loop, records, _ = make_loop(ScriptedModel([0.9]))
    loop.start(3.0, 9)
    assert [r.scheduled_s for r in records] == pytest.approx([100.0 + k / 3 for k in range(9)])
    assert [r.index for r in records] == list(range(9))
    first = records[0]
    assert first.p == 0.9 and first.state == "SAFE" and first.frame_index == 0
    assert set(first.timings_s) == {"grab", "preprocess", "infer", "decide", "audio"}
    assert first.input_tensor is first.frame.image_bgr  # the preprocessed frame is in the record


def test_ready_only_after_the_first_successful_inference():
    loop, records, _ = make_loop(ScriptedModel([None, None, 0.9]), recover_after_s=2.0)
    loop.start(3.0, 10)
    assert records[0].fault.startswith("model error") and records[2].p == 0.9
    # the first good inference is tick 2; the fault clears 2 s (recover_after_s) later, at tick 8: ready then
    assert [r.fault is not None for r in records] == [True] * 8 + [False] * 2
    assert [r.sound for r in records] == ["fault"] + [None] * 7 + ["ready", None]


def test_a_setting_that_does_not_fit_the_frames_is_refused_before_any_inference_and_a_fault_after(caplog):
    """Found by an audit: a fisheye centre outside the picture (or a stereo model on a mono camera) failed on
    every frame as a "model error", so replay, tune and evaluate reported a quiet walk and `run` played the
    fault sound for ever, exit 0."""
    from walkaid.errors import UserError

    def refusing(image):
        raise UserError("fisheye centre (5000, 128) lies outside the 256x256 lens image")

    loop, records, _ = make_loop(ScriptedModel([0.9]))
    with pytest.raises(UserError, match=r"^frame 2: fisheye centre \(5000, 128\) lies outside"):
        loop.preprocess = refusing
        loop.start(3.0, 5)
    assert loop.summary.inferences == 0 and len(records) == 2  # the first SETTING_ERROR_FRAMES - 1 were held
    assert not any(r.fault or r.sound for r in records)  # no fault sound before the stop's (a review)
    assert "frame 0 not inferred: fisheye centre" in caplog.text and not any(r.exc_info for r in caplog.records)
    # a camera still settling may send one odd first frame: a brief fault, not the end of the run
    loop, records, _ = make_loop(ScriptedModel([0.9]), recover_after_s=1.0)
    odd = [True, True]

    def settling(image):
        if odd.pop() if odd else False:
            raise UserError("fisheye centre (5000, 128) lies outside the 256x256 lens image")
        return image

    loop.preprocess = settling
    loop.start(3.0, 8)
    assert [r.p for r in records] == [None, None] + [0.9] * 6
    assert not any(r.fault for r in records) and [r.sound for r in records][2] == "ready"  # held, no fault, no traceback
    # once frames were inferred, the same error is a fault the wearer hears, and the loop goes on
    loop, records, _ = make_loop(ScriptedModel([0.9]))
    calls = []

    def fails_later(image):
        calls.append(1)
        if len(calls) > 2:
            raise UserError("the frame changed size")
        return image

    loop.preprocess = fails_later
    loop.start(3.0, 6)
    assert [r.fault is not None for r in records] == [False, False, True, True, True, True]
    assert loop.summary.first_model_error == "model error: UserError: the frame changed size"
    assert "fault" in [r.sound for r in records]


def test_ready_never_comes_just_before_a_warning():
    """Found by a tester: a walk starting in front of an obstacle played the rising "ready" at 0 s (p 0.005,
    the dwell not yet over), then the warning 0.67 s later."""
    dwell = HysteresisSettings(0.45, 0.6, 0.6, 1.0)
    loop, records, _ = make_loop(ScriptedModel([0.1] * 9 + [0.9] * 12), settings=dwell)
    loop.start(3.0, 21)
    assert [s for _, s in sounds(records)][:1] == ["hazard"] and "ready" not in [s for _, s in sounds(records)]
    loop, records, _ = make_loop(ScriptedModel([0.1, 0.9, 0.9]), settings=dwell)  # a dip shorter than the dwell
    loop.start(3.0, 3)
    assert sounds(records) == [(0.333, "ready")]
    # found by a review: "recovered" as a fault cleared with a warning pending, and a "ready" queued behind a fault
    # sound, still came just before the warning
    slow = HysteresisSettings(0.45, 0.6, 1.0, 1.0)
    loop, records, _ = make_loop(ScriptedModel([0.9] * 3 + [None] * 2 + [0.9] * 4 + [0.1] * 12), settings=slow,
                                 recover_after_s=2.0)
    loop.start(3.0, 21)
    heard = [s for _, s in sounds(records)]
    assert heard[:3] == ["ready", "fault", "hazard"] and "recovered" not in heard
    loop, records, _ = make_loop(ScriptedModel([None] * 11 + [0.9] * 7 + [0.1] * 12), settings=slow)
    loop.start(3.0, 30)
    heard = [s for _, s in sounds(records)]
    assert heard[:3] == ["fault", "fault", "hazard"] and "ready" not in heard


def test_hazard_sound_starts_in_the_tick_that_decided_it():
    loop, records, _ = make_loop(ScriptedModel([0.9, 0.9, 0.1]))
    loop.start(3.0, 4)
    hazard = next(r for r in records if r.sound == "hazard")
    assert hazard.index == 2 and hazard.state == "UNSAFE"
    assert hazard.latency_s == pytest.approx(0.0)  # virtual clock: capture and sound in one instant


def test_camera_loss_gives_the_fault_sound_within_a_second_then_recovered():
    clock = VirtualClock(100.0)
    source = ScriptedSource(clock, dark=lambda t: 102.0 <= t < 109.0)
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=source, lost_after_s=1.0, recover_after_s=2.0)
    loop.start(3.0, 3 * 14)
    fault = next(r for r in records if r.sound == "fault")
    last_frame_s = max(r.capture_time_s for r in records if r.capture_time_s and r.capture_time_s < 102.0)
    assert 1.0 < fault.t_s - last_frame_s <= 1.0 + 1.0  # declared after lost_after_s, heard within 1 s
    assert fault.fault.startswith("camera lost")
    back = next(r for r in records if r.sound == "recovered")
    assert back.t_s == pytest.approx(109.0 + 2.0, abs=0.34)  # frames return at 109 s: good for recover_after_s
    timeline = sounds(records)
    assert [s for _, s in timeline] == ["ready", "fault", "fault", "recovered"]  # repeated after fault_repeat_s
    assert timeline[2][0] - timeline[1][0] == pytest.approx(5.0, abs=0.34)
    assert all(r.p is None for r in records if 102.0 <= r.t_s < 109.0)


class _JudgedView:
    """A preprocessing whose verdict on the camera's view is scripted: wrong from the ``wrong_from``-th frame it
    reads until the ``right_from``-th (the camera reopened as the fisheye the config describes)."""

    def __init__(self, wrong_from, right_from):
        self.calls, self.wrong_from, self.right_from = 0, wrong_from, right_from
        self.view_problem = None

    def __call__(self, image):
        self.calls += 1
        wrong = self.wrong_from <= self.calls < self.right_from
        self.view_problem = "camera view: frames 8x6: 99% of the frame outside the fisheye circle is lit" if wrong else None
        return image


def test_frames_that_are_no_fisheyes_view_are_a_fault_the_wearer_hears_while_hazards_are_still_warned_of():
    """Found in session 37's notes: the verdict was on the console and in the event log only, so a wearer alone
    walked on a camera or circle the model cannot read, trusting warnings that mean little."""
    loop, records, _ = make_loop(ScriptedModel([0.9]), recover_after_s=2.0)
    loop.preprocess = _JudgedView(wrong_from=5, right_from=25)
    loop.start(3.0, 36)
    faults = [r.fault for r in records]
    assert faults[:4] == [None] * 4 and all(f.startswith("camera view: frames 8x6") for f in faults[4:24])
    assert faults[30:] == [None] * 6  # cleared recover_after_s after the last wrong frame
    timeline = sounds(records)
    assert [s for _, s in timeline] == ["ready", "fault", "fault", "recovered"]
    assert [t for t, s in timeline if s == "fault"] == pytest.approx([4 / 3, 4 / 3 + 5], abs=0.01)  # every fault_repeat_s
    # the frames are inferred and decided as ever: a hazard on them is warned of during the fault
    loop, records, _ = make_loop(ScriptedModel([0.9] * 9 + [0.1]), recover_after_s=2.0)
    loop.preprocess = _JudgedView(wrong_from=5, right_from=10**6)
    loop.start(3.0, 18)
    assert all(r.fault for r in records[4:]) and [r.state for r in records][9] == "UNSAFE"
    assert sounds(records) == [(0.0, "ready"), (1.333, "fault"), (3.0, "hazard"), (5.0, "hazard")]


def test_a_camera_view_fault_leaves_a_flickering_cameras_losses_and_warnings_as_they_were():
    """Found by a review: the view problem renewed the debounced fault on every good frame, so a camera hovering near
    lost_after_s never counted as recovering, each drop-out was a new loss that reset the hysteresis, and the
    hazard it showed (p = 0.1 on every frame) was never warned of."""
    from walkaid.config import WalkaidConfig

    settings = HysteresisSettings.from_config(WalkaidConfig().hysteresis)
    runs = {}
    for wrong in (False, True):
        clock = VirtualClock(100.0)
        source = ScriptedSource(clock, dark=lambda t: (t - 100.0) % 1.2 > 0.05)  # one frame, then 1.1 s of none
        loop, records, _ = make_loop(ScriptedModel([0.1]), clock=clock, source=source, settings=settings,
                                     recover_after_s=2.0, lost_after_s=1.0)
        loop.preprocess = _JudgedView(wrong_from=1 if wrong else 10**6, right_from=10**6)
        loop.start(3.0, 90)
        runs[wrong] = [(r.state, r.sound in ("hazard", "urgent")) for r in records]
        assert all(r.fault for r in records) == wrong
    assert [state for state, _ in runs[True]] == [state for state, _ in runs[False]]  # the same judgements, and warned of
    assert sum(hazard for _, hazard in runs[True]) >= 3  # (the sounds differ: the view's fault sound every 5 s)


def test_a_camera_loss_that_clears_during_a_camera_view_fault_says_the_view_fault_goes_on(caplog):
    """Found in session 39's notes: "fault cleared: camera lost" was logged while the wearer still heard the view's
    fault, so a caregiver reading the log took the aid to be trusted again."""
    clock = VirtualClock(100.0)
    source = ScriptedSource(clock, dark=lambda t: 102.0 <= t < 104.0)
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=source, recover_after_s=1.0, lost_after_s=1.0)
    loop.preprocess = _JudgedView(wrong_from=1, right_from=10**6)
    caplog.set_level("INFO", logger="walkaid.runtime.loop")
    loop.start(3.0, 30)
    assert any((r.fault or "").startswith("camera lost") for r in records) and records[-1].fault.startswith("camera view")
    assert "fault cleared: camera lost" in caplog.text
    assert all(line.endswith("(the camera-view fault goes on)") for line in caplog.text.splitlines() if "fault cleared" in line)


def test_model_error_keeps_running_resets_state_and_recovers():
    model = ScriptedModel([0.9, 0.9, None, 0.9, 0.9])
    loop, records, _ = make_loop(model, recover_after_s=2.0)
    summary = loop.start(3.0, 11)
    assert summary.ticks == 11 and summary.model_errors == 1 and summary.faults == 1
    # good again from tick 3 (1.0 s): "recovered" after recover_after_s more, at tick 9
    assert [r.sound for r in records] == ["ready", None, "fault"] + [None] * 6 + ["recovered", None]
    assert [r.p for r in records][2:4] == [None, 0.9]
    assert model.resets == 2  # initial state, then again after the error


def test_nan_probability_counts_as_a_model_error():
    loop, records, _ = make_loop(ScriptedModel([float("nan")]))
    loop.start(3.0, 2)
    assert records[0].fault and records[0].sound == "fault"


def test_an_overrun_skips_ticks_instead_of_queueing_them(caplog):
    clock = VirtualClock(0.0)
    model = ScriptedModel([0.9], clock=clock, work_s=0.0)
    loop, records, _ = make_loop(model, clock=clock)
    original = model.step

    def slow_once(x, state):
        if model.steps == 2:
            clock.advance(0.8)  # tick 2 takes 0.8 s: ticks 3 and 4 are due and gone
        return original(x, state)

    model.step = slow_once
    loop.start(3.0, 6)
    assert [r.index for r in records] == [0, 1, 2, 5, 6, 7]
    assert records[3].skipped_ticks == 2 and loop.summary.skipped_ticks == 2
    assert records[3].scheduled_s == pytest.approx(5 / 3)
    assert "skipping 2 tick" in caplog.text


def test_no_drift_over_a_simulated_hour():
    result = simulated_drift(3.0, hours=1.0, seed=1)
    assert result["ticks"] == 3 * 3600 and result["skipped_ticks"] == 0
    assert abs(result["last_tick_error_s"]) < 1e-6
    assert result["frames_used"] == 3 * 3600  # every frame of the walk, none repeated or lost


def test_stops_when_the_source_is_finished():
    clock = VirtualClock()
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=ScriptedSource(clock, frames=5))
    summary = loop.start(3.0)
    assert summary.stopped_by == "source finished" and len([r for r in records if r.frame is not None]) == 5


def test_stop_from_another_thread_ends_the_loop():
    loop, records, _ = make_loop(ScriptedModel([0.9]))
    loop.observers.append(lambda r: loop.stop() if r.index == 3 else None)
    summary = loop.start(3.0)
    assert summary.stopped_by == "stop" and len(records) == 4


def test_a_failing_observer_does_not_stop_the_warnings(caplog):
    def broken(record):
        raise OSError("disk full")

    loop, records, _ = make_loop(ScriptedModel([0.9, 0.1]), observers=[broken])
    loop.start(3.0, 3)
    assert [r.sound for r in records][:2] == ["ready", "hazard"]
    assert "observer" in caplog.text


def test_directional_cue_pans_towards_the_residual():
    loop, records, _ = make_loop(ScriptedModel([0.1], energies=(3.0, 1.0, 0.0)), directional_cue=True)
    loop.start(3.0, 1)
    assert records[0].sound == "hazard" and records[0].pan == pytest.approx(-0.75)
    loop, records, _ = make_loop(ScriptedModel([0.1], energies=(3.0, 1.0, 0.0)), directional_cue=False)
    loop.start(3.0, 1)
    assert records[0].pan == 0.0


def test_event_dict_is_plain_json():
    import json

    loop, records, _ = make_loop(ScriptedModel([0.1]))
    loop.start(3.0, 1)
    event = records[0].to_event()
    assert json.loads(json.dumps(event))["sound"] == "hazard"
    assert "timings_ms" not in records[0].to_event(timings=False)


def test_watchdog_alarms_while_a_tick_hangs():
    alarms = []
    dog = Watchdog(0.05, alarms.append, repeat_s=0.1)
    dog.start()
    try:
        dog.busy(True)
        # at once, then every repeat_s for as long as it hangs (found by an audit: one alarm then silence passed)
        assert wait_until(lambda: len(alarms) >= 3, 5.0)
        dog.busy(False)
        count = len(alarms)
    finally:
        dog.stop()
    assert count >= 3 and dog.stalls == len(alarms) and all(s > 0.05 for s in alarms)  # each alarm says how long
    assert all(later > earlier + 0.05 for earlier, later in zip(alarms, alarms[1:]))  # the hang, longer each time


def step(preprocess, frame):
    """The live preprocessing of one frame, with the camera-view look the loop makes after the tick's sound."""
    x = preprocess(frame)
    preprocess.look_due()
    return x


def test_a_circle_set_for_other_frames_is_a_fault_that_holds_until_frames_of_another_size_are_judged_right(caplog):
    """Found in session 37's notes: fisheye.radius_px far larger than the frame drew no word (no surround to be
    lit). And found by a review: at a new size the verdict was dropped at once, then judged again 5 frames later,
    so the wearer heard "recovered" and the fault again."""
    from walkaid.config import FisheyeConfig
    from walkaid.data.fisheye import SURROUND_FRAMES
    from walkaid.runtime.loop import make_preprocess

    caplog.set_level("INFO", logger="walkaid.runtime.loop")
    rng = np.random.default_rng(0)

    def fisheye_frame(h, w):
        yy, xx = np.mgrid[:h, :w]
        image = cv2.GaussianBlur(rng.integers(60, 255, (h, w, 3), dtype=np.uint8), (5, 5), 0)
        return image * (np.hypot(xx - (w - 1) / 2, yy - (h - 1) / 2) <= min(h, w) / 2)[..., None].astype(np.uint8)

    said = []
    preprocess = make_preprocess(FisheyeConfig(radius_px=500), 16, on_view_warning=lambda words, fault: said.append(fault))
    for _ in range(SURROUND_FRAMES - 1):
        step(preprocess, fisheye_frame(96, 192))
    assert preprocess.view_problem is None and not said  # judged on the first frames together
    step(preprocess, fisheye_frame(96, 192))
    assert preprocess.view_problem.startswith("camera view: frames 192x96: the fisheye circle in these frames measures centre (")
    assert "where the config places it at (95.5, 47.5), radius 500.0 px" in preprocess.view_problem and said == [True]
    wrong = preprocess.view_problem
    for k in range(SURROUND_FRAMES):  # the camera reopened at a size the circle fits: the verdict holds until judged
        assert preprocess.view_problem == wrong
        step(preprocess, fisheye_frame(1000, 1000))
    assert preprocess.view_problem is None and said == [True, False]  # the end in the event log too
    assert "frames 1000x1000: the camera-view fault ends: a view of the configured fisheye" in caplog.text


def test_the_camera_view_is_judged_again_at_the_same_size_and_told_only_when_the_verdict_changes(monkeypatch, caplog):
    """Found in session 39's notes: the view was judged once per frame size, so a fault (a camera held the wrong way
    at the start, a circle misjudged) lasted the whole walk, and a camera swapped for another of the same size later
    was never judged. Now later frames are judged again; a verdict the same as the last is not told again."""
    from walkaid.config import FisheyeConfig
    from walkaid.data.fisheye import SURROUND_FRAMES
    from walkaid.data import view_check
    from walkaid.data.view_check import LOOK_EVERY_FRAMES
    from walkaid.runtime.loop import make_preprocess

    looked, look = [], view_check.look
    monkeypatch.setattr(view_check, "look", lambda *args: looked.append(1) or look(*args))
    caplog.set_level("INFO", logger="walkaid.runtime.loop")
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:96, 0:96]  # (the lens edge is measured on frames over 64 px or so)
    fisheye = rng.integers(60, 255, (96, 96, 3), dtype=np.uint8) * (np.hypot(xx - 47.5, yy - 47.5) <= 48)[..., None].astype(np.uint8)
    lit = rng.integers(60, 255, (96, 96, 3), dtype=np.uint8)  # a rectilinear camera's view, lit to its corners
    said = []
    preprocess = make_preprocess(FisheyeConfig(), 16, on_view_warning=lambda words, fault: said.append(fault))

    def feed(frame, n):
        problems = []
        for _ in range(n):
            step(preprocess, frame)
            problems.append(preprocess.view_problem)
        return problems

    assert feed(lit, SURROUND_FRAMES)[-1].startswith("camera view: frames 96x96: ") and said == [True]
    assert all(feed(lit, LOOK_EVERY_FRAMES * SURROUND_FRAMES)) and said == [True]  # judged again: not told again
    assert len(looked) == 2 * SURROUND_FRAMES  # every first frame, then one in LOOK_EVERY_FRAMES: a few ms each
    assert caplog.text.count("outside the fisheye circle is lit") == 1
    problems = feed(fisheye, LOOK_EVERY_FRAMES * SURROUND_FRAMES)  # the camera put right: the fault ends
    assert problems[-1] is None and "the camera-view fault ends: a view of the configured fisheye" in caplog.text
    ended = problems.index(None)
    assert 0 < ended <= 3 * LOOK_EVERY_FRAMES and not any(problems[ended:])  # held until judged, then over for good
    assert said == [True, False]
    problems = feed(lit, LOOK_EVERY_FRAMES * SURROUND_FRAMES)  # swapped for a camera of the same size
    assert problems[-1] is not None and said == [True, False, True]
    assert caplog.text.count("outside the fisheye circle is lit") == 2


def _lit_and_fisheye_frames(rng, n=96):
    yy, xx = np.mgrid[0:n, 0:n]
    inside = (np.hypot(xx - (n - 1) / 2, yy - (n - 1) / 2) <= n / 2)[..., None].astype(np.uint8)
    return (lambda: rng.integers(60, 255, (n, n, 3), dtype=np.uint8),  # a rectilinear camera's view, lit to its corners
            lambda: rng.integers(60, 255, (n, n, 3), dtype=np.uint8) * inside)  # the configured fisheye's


def test_a_camera_view_fault_whose_measures_vary_look_to_look_is_told_once(caplog):
    """Found by a review: a verdict the same as the last was told again whenever its words differed, and they hold
    measures (the share lit, a circle's centre): an unchanged rectilinear camera filled the event log every 10 s."""
    from walkaid.config import FisheyeConfig
    from walkaid.data.fisheye import surround_lit_share
    from walkaid.data.view_check import LOOK_EVERY_FRAMES
    from walkaid.runtime.loop import make_preprocess

    rng = np.random.default_rng(1)
    lit, _ = _lit_and_fisheye_frames(rng)
    said = []
    preprocess = make_preprocess(FisheyeConfig(), 16, on_view_warning=lambda words, fault: said.append(words))
    shares = []
    for _ in range(12 * LOOK_EVERY_FRAMES):
        frame = lit()
        frame[: int(rng.integers(0, 40))] = 0  # a dark band of a height that varies: the share lit, in the words, varies
        step(preprocess, frame)
        shares.append(surround_lit_share(frame, FisheyeConfig()))
    assert max(shares) - min(shares) > 0.2 and preprocess.view_problem.startswith("camera view: frames 96x96: ")
    assert len(said) == 1 and caplog.text.count("outside the fisheye circle is lit") == 1


def test_a_dark_scene_does_not_end_a_camera_view_fault(caplog):
    """Found by a review: a verdict that saw nothing either way (no lens edge measured: a dark scene) counted as a
    view of the fisheye, so one dim look ended a real fault and the wearer heard "recovered"."""
    from walkaid.config import FisheyeConfig
    from walkaid.data.view_check import LOOK_EVERY_FRAMES
    from walkaid.runtime.loop import make_preprocess

    caplog.set_level("INFO", logger="walkaid.runtime.loop")
    rng = np.random.default_rng(2)
    lit, _ = _lit_and_fisheye_frames(rng)
    _, fisheye = _lit_and_fisheye_frames(rng, 128)

    def lamp(n):  # a lamp, dark all round
        yy, xx = np.mgrid[0:n, 0:n]
        return np.where((np.hypot(xx - (n - 1) / 2, yy - (n - 1) / 2) <= n / 8)[..., None], 220, 0).astype(np.uint8).repeat(3, axis=2)

    said = []
    preprocess = make_preprocess(FisheyeConfig(), 16, on_view_warning=lambda words, fault: said.append(fault))
    for _ in range(5):
        step(preprocess, lit())
    assert preprocess.view_problem is not None and said == [True]
    with pytest.raises(Exception, match="frame is uint16"):  # one frame the preprocessing refuses, of another size
        step(preprocess, np.zeros((80, 96, 3), np.uint16))
    for _ in range(10 * LOOK_EVERY_FRAMES):  # dark outside the circle, and no lens edge: no sign either way
        step(preprocess, lamp(96))
        assert preprocess.view_problem is not None
    for _ in range(3 * LOOK_EVERY_FRAMES):  # nor at a new size: the fault judged on the last holds
        step(preprocess, lamp(128))
        assert preprocess.view_problem is not None
    assert said == [True] and "fault ends" not in caplog.text
    for _ in range(5 * LOOK_EVERY_FRAMES):  # the fisheye's own edge on the configured circle: the fault ends
        step(preprocess, fisheye())
    assert preprocess.view_problem is None and said == [True, False]
    assert "frames 128x128: the camera-view fault ends: a view of the configured fisheye" in caplog.text


def test_a_view_largely_off_a_new_frame_size_is_told_while_a_fault_of_the_last_size_holds(caplog):
    """Found by a review: with a camera-view fault of one frame size held, frames of another size whose view lies
    mostly off the frame (a warning, with no sign either way of the lens: a dark scene) were not told at all."""
    from walkaid.config import FisheyeConfig
    from walkaid.data.view_check import LOOK_EVERY_FRAMES
    from walkaid.runtime.loop import make_preprocess

    rng = np.random.default_rng(4)
    said = []
    cfg = FisheyeConfig(radius_px=100)  # a circle set for frames 200 px across
    preprocess = make_preprocess(cfg, 16, on_view_warning=lambda words, fault: said.append((words, fault)))
    for _ in range(5):  # a rectilinear camera, lit to its corners: a fault
        step(preprocess, rng.integers(60, 255, (200, 200, 3), dtype=np.uint8))
    assert preprocess.view_problem is not None and said[0][1] is True and "lit" in said[0][0]
    for _ in range(3 * LOOK_EVERY_FRAMES):  # reopened at 64 px, in the dark: most of that circle lies off these frames
        step(preprocess, np.zeros((64, 64, 3), np.uint8))
    assert preprocess.view_problem is not None and preprocess.view_problem.startswith("camera view: frames 200x200: ")
    assert len(said) == 2 and said[1][1] is True  # told once, the fault of the other frames still held
    assert said[1][0].startswith("frames 64x64: ") and "lies outside the frame (fisheye.radius_px 100)" in said[1][0]
    assert "frames 64x64: " in caplog.text and "(the camera-view fault of frames 200x200 goes on)" in caplog.text
    for _ in range(3):  # found by a review: each return to a size told its fault or its warning again
        for _ in range(6):
            step(preprocess, rng.integers(60, 255, (200, 200, 3), dtype=np.uint8))
        for _ in range(6):
            step(preprocess, np.zeros((64, 64, 3), np.uint8))
    assert len(said) == 2 and preprocess.view_problem is not None


def test_a_stray_frame_does_not_make_a_view_warning_of_the_faults_own_frames_be_told(caplog):
    """Found by a review: after one frame of another size, a dark verdict on the fault's own frames told their
    off-frame warning, as a fault, and again after every stray frame (never without one)."""
    from walkaid.config import FisheyeConfig
    from walkaid.runtime.loop import make_preprocess

    rng = np.random.default_rng(6)
    said = []
    cfg = FisheyeConfig(radius_px=100, center_x_px=30)  # about a third of the view off 200 px frames
    preprocess = make_preprocess(cfg, 16, on_view_warning=lambda words, fault: said.append((words, fault)))
    for _ in range(2):
        for _ in range(5):
            step(preprocess, rng.integers(60, 255, (200, 200, 3), dtype=np.uint8))  # lit: the fault
        step(preprocess, np.zeros((64, 64, 3), np.uint8))  # one stray frame of another size
        for _ in range(6):
            step(preprocess, np.zeros((200, 200, 3), np.uint8))  # dark: judged again, no sign either way
    assert preprocess.view_problem is not None and len(said) == 1 and "lit" in said[0][0]


def test_a_held_camera_view_fault_is_not_told_again_after_one_frame_of_another_size(caplog):
    """Found by a review: one readable frame of another size between frames of the first made the fault held on
    them be told again once they were judged again (an ERROR and an event-log line for a fault that never ended)."""
    from walkaid.config import FisheyeConfig
    from walkaid.data.view_check import LOOK_EVERY_FRAMES
    from walkaid.runtime.loop import make_preprocess

    rng = np.random.default_rng(5)
    lit, fisheye = _lit_and_fisheye_frames(rng)
    lit_128, _ = _lit_and_fisheye_frames(rng, 128)
    said = []
    preprocess = make_preprocess(FisheyeConfig(), 16, on_view_warning=lambda words, fault: said.append((words, fault)))
    for _ in range(5):
        step(preprocess, lit())
    assert preprocess.view_problem is not None and len(said) == 1
    step(preprocess, lit_128())  # one stray frame of another size
    for _ in range(3 * LOOK_EVERY_FRAMES):
        step(preprocess, lit())
        assert preprocess.view_problem is not None
    assert len(said) == 1 and caplog.text.count("outside the fisheye circle is lit") == 1
    for _ in range(5 * LOOK_EVERY_FRAMES):  # put right: the fault ends, and is told to
        step(preprocess, fisheye())
    assert preprocess.view_problem is None and said[-1] == (None, False)
    for _ in range(5 * LOOK_EVERY_FRAMES):  # wrong again: a new fault, told again
        step(preprocess, lit())
    assert preprocess.view_problem is not None and [fault for _, fault in said] == [True, False, True]


def test_a_held_fault_that_changes_kind_and_back_is_told_each_time_and_no_warning_of_a_size_told_a_fault():
    """Found by a second review: remembering every (size, kind) told while a fault held made a fault that went from
    "lit" to "circle" and back at the same size silent on its return (the last thing told was "circle"); and a
    size told a fault could still be told a warning, as a fault, once frames of another size had been told one."""
    import cv2

    from walkaid.config import FisheyeConfig
    from walkaid.data.view_check import LOOK_EVERY_FRAMES
    from walkaid.runtime.loop import make_preprocess

    rng = np.random.default_rng(7)

    def lit(n):
        return rng.integers(60, 255, (n, n, 3), dtype=np.uint8)

    def disc(n, r):  # a fisheye's circle of radius r, dark outside it
        yy, xx = np.mgrid[:n, :n]
        image = cv2.GaussianBlur(rng.integers(60, 255, (n, n, 3), dtype=np.uint8), (5, 5), 0)
        return image * (np.hypot(xx - (n - 1) / 2, yy - (n - 1) / 2) <= r)[..., None].astype(np.uint8)

    said = []
    preprocess = make_preprocess(FisheyeConfig(radius_px=100), 16, on_view_warning=lambda words, fault: said.append((words, fault)))
    for frame in (lambda: lit(200), lambda: disc(200, 70), lambda: lit(200)):  # lit, a circle far from the set one, lit
        for _ in range(6 * LOOK_EVERY_FRAMES):
            step(preprocess, frame())
    kinds = ["lit" if "is lit" in words else "circle" if "circle in these frames measures" in words else words
             for words, _ in said]
    assert kinds == ["lit", "circle", "lit"] and all(fault for _, fault in said)

    said.clear()
    preprocess = make_preprocess(FisheyeConfig(radius_px=100, center_x_px=30), 16,
                                 on_view_warning=lambda words, fault: said.append((words, fault)))
    for frame in (lambda: lit(200), lambda: lit(128), lambda: np.zeros((200, 200, 3), np.uint8)):
        for _ in range(6 * LOOK_EVERY_FRAMES):  # a fault at 200 px, one at 128 px, then 200 px frames in the dark
            step(preprocess, frame())
    assert [words.split(":")[0] for words, _ in said] == ["frames 200x200", "frames 128x128"]
    assert preprocess.view_problem is not None


def test_the_camera_view_check_is_made_after_the_ticks_sound():
    """The check costs about 10 ms a 1920x960 frame: made before the model, it delayed the warnings of the ticks
    it looked at (capture to sound start p99 30 ms in walkaid bench live, 16 ms without it)."""
    order = []

    class Preprocess:
        view_problem = None

        def __call__(self, image):
            order.append("preprocess")
            return image

        def look_due(self):
            order.append("look")

    class Sink(NullSink):
        def play(self, samples, at_s, sound=None):
            order.append("sound")

    loop, records, _ = make_loop(ScriptedModel([0.1]), sink=Sink())
    loop.preprocess = Preprocess()
    loop.start(3.0, 3)
    assert order[:3] == ["preprocess", "sound", "look"] and order.count("look") == 3
    assert all("view" in r.timings_s for r in records)


def test_a_camera_view_check_that_breaks_does_not_fail_the_frame(monkeypatch, caplog):
    """The check is beside the aid's work: an exception in it (none is known) must not turn frames into model errors."""
    from walkaid.config import FisheyeConfig
    from walkaid.data import view_check
    from walkaid.runtime.loop import make_preprocess

    def broken(*args, **kwargs):
        raise ValueError("a defect in the check")

    monkeypatch.setattr(view_check, "look", broken)
    preprocess = make_preprocess(FisheyeConfig(), 16)
    for _ in range(3):
        assert step(preprocess, np.zeros((40, 40, 3), np.uint8)).shape == (1, 3, 16, 16)
    assert caplog.text.count("the camera-view check failed") == 1 and preprocess.view_problem is None


@pytest.mark.parametrize("broken_part", ["look", "verdict"])
def test_a_camera_view_check_that_breaks_is_tried_again_and_keeps_no_fault_of_another_size(monkeypatch, caplog, broken_part):
    """Found by a review: a check that raised was never tried again at that size, so a fault judged before it stayed
    for good (even one of frames of another size); and one in the verdict failed every frame after it."""
    from walkaid.config import FisheyeConfig
    from walkaid.data import view_check
    from walkaid.data.view_check import LOOK_EVERY_FRAMES
    from walkaid.runtime.loop import FAILED_TRIES, make_preprocess

    rng = np.random.default_rng(3)
    lit, _ = _lit_and_fisheye_frames(rng)
    lit_128, fisheye = _lit_and_fisheye_frames(rng, 128)
    said = []
    preprocess = make_preprocess(FisheyeConfig(), 16, on_view_warning=lambda words, fault: said.append((words, fault)))
    for _ in range(5):
        step(preprocess, lit())
    assert preprocess.view_problem is not None
    working, broken = getattr(view_check, broken_part), [True]

    def sometimes(*args):
        if broken[0]:
            raise ValueError("a defect in the check")
        return working(*args)

    monkeypatch.setattr(view_check, broken_part, sometimes)
    for _ in range((FAILED_TRIES - 1) * LOOK_EVERY_FRAMES):  # the camera reopened at another size: the check breaks
        assert step(preprocess, fisheye()).shape == (1, 3, 16, 16)
    assert preprocess.view_problem is not None  # a passing failure does not drop the fault
    for _ in range(LOOK_EVERY_FRAMES):
        assert step(preprocess, fisheye()).shape == (1, 3, 16, 16)
    assert caplog.text.count("the camera-view check failed") == 1  # logged once, however often it is tried
    assert preprocess.view_problem is None and "frames 128x128: these frames cannot be judged" in caplog.text
    assert said[-1] == ("frames 128x128: these frames cannot be judged (3 checks in a row raised)", False)  # told
    broken[0] = False
    for _ in range(5 * LOOK_EVERY_FRAMES):  # tried again one frame in LOOK_EVERY_FRAMES: judged once it works
        step(preprocess, lit_128())
    assert preprocess.view_problem.startswith("camera view: frames 128x128: ")


def test_the_live_preprocessing_warns_once_per_camera_shape_when_the_frame_is_no_fisheyes_view(caplog):
    """Found by an audit: `walkaid run` on a rectilinear webcam (lit to its corners) judged its frames without a word.
    The verdict is the median over the first frames of a shape: one dark frame while exposure settles is not it."""
    from walkaid.config import FisheyeConfig
    from walkaid.data.fisheye import SURROUND_FRAMES
    from walkaid.runtime.loop import make_preprocess

    preprocess = make_preprocess(FisheyeConfig(), 16)
    rng = np.random.default_rng(0)
    lit = rng.integers(60, 255, (40, 40, 3), dtype=np.uint8)
    step(preprocess, lit // 8)  # dark while the exposure settles
    for _ in range(2 * SURROUND_FRAMES):
        step(preprocess, lit)
    assert caplog.text.count("outside the fisheye circle is lit") == 1 and "frames 40x40" in caplog.text
    assert preprocess.view_problem.startswith("camera view: frames 40x40: ")  # the loop's fault, while these frames come
    caplog.clear()
    _, fisheye = _lit_and_fisheye_frames(rng)  # (96 px: its lens edge is measured, which ends the fault)
    for _ in range(SURROUND_FRAMES):
        step(preprocess, fisheye())  # the camera reopened at another size, now a fisheye's view: dark outside its circle
    assert "outside the fisheye circle" not in caplog.text and preprocess.view_problem is None
    with pytest.raises(Exception, match="frame is uint16"):  # a frame the preprocessing refuses is named for what it is, not warned of
        step(preprocess, np.full((40, 40, 3), 256, np.uint16))
    assert "outside the fisheye circle" not in caplog.text
