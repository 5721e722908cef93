"""Fault injection: each way the aid could go silent or freeze, made to happen, with what it must do.

The deadlines are the product's own (docs/architecture.md, "Live loop"): a fault in the event
log and the fault sound within 1.5 s where the wearer's aid is affected, one fault and one
recovery for a slow or flickering camera, exit 130 / 143 within 5 s of a signal, exit 2 with
one line for what the user can fix, no traceback, nothing already written lost.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import wave
from pathlib import Path

import cv2
import numpy as np
import pytest

from walkaid.cli import main
from walkaid.config import parse_config
from walkaid.data.walk import WalkMeta
from walkaid.data.walk_writer import WalkWriter
from walkaid.errors import UserError
from walkaid.runtime.camera import CameraSource
from walkaid.runtime.clock import SystemClock, VirtualClock
from walkaid.runtime.guard import GuardedSink
from walkaid.runtime.hysteresis import HysteresisSettings
from walkaid.runtime.live import run_live
from walkaid.runtime.scheduler import SchedulerSettings, Sound
from walkaid.runtime.sources import Frame, VideoFileSource

from .fakes import (FakeDevice, ScriptedModel, ScriptedSource, TimedSource, ends_with_the_fault_sound, make_loop, picture,
                    require_portaudio, wait_until)

DEADLINE_S = 1.5  # fault event and fault sound after the wearer's aid is affected
# How long a signalled process may take to exit before the test calls it hung. Not a performance
# target (none is asserted here): a replay finishes its video, audio and report first, which on
# two shared, busy cores has taken more than 15 s.
HANG_S = 60.0


@pytest.fixture(scope="module")
def long_walk(tmp_path_factory):
    """100 s of random 32 x 24 frames: far longer than any test waits."""
    rng = np.random.default_rng(1)
    path = tmp_path_factory.mktemp("walk") / "walk"
    with WalkWriter(path, WalkMeta(fps=3.0, width_px=32, height_px=24), video="png") as writer:
        for i in range(300):
            writer.add(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    return path


def write_config(tmp_path, text=""):
    path = tmp_path / "walkaid.yaml"
    audio = "" if "audio:" in text else f"audio:\n  backend: recording\n  recording_path: {tmp_path / 'audio.wav'}\n"
    path.write_text(f"{audio}logging:\n  event_log: {tmp_path / 'events.jsonl'}\n{text}")
    return path


def events_of(tmp_path):
    path = tmp_path / "events.jsonl"
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines(keepends=True) if line.endswith("\n")]  # not a half-written last line


def walkaid(*args, env=None, cwd=None):
    return subprocess.Popen([sys.executable, "-m", "walkaid", *args], stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **(env or {})}, cwd=cwd)


def stop_with(process, signal_name):
    """Send the signal; (exit code, stderr). Kills the process if it hangs."""
    process.send_signal(getattr(signal, signal_name))
    try:
        code = process.wait(timeout=HANG_S)
    finally:
        if process.poll() is None:
            process.kill()
    return code, process.stderr.read()


def wait_for_events(tmp_path, condition, timeout_s=60):
    assert wait_until(lambda: condition(events_of(tmp_path)), timeout_s), events_of(tmp_path)[-5:]


# --------------------------------------------------------------------------- sound output


def test_an_alsa_device_that_stops_taking_samples_is_a_fault_and_sigterm_still_ends_the_aid(tmp_path, stub, long_walk):
    """sounddevice through an ALSA file device writing to a FIFO that the test stops reading."""
    require_portaudio()
    fifo = tmp_path / "speaker.fifo"
    os.mkfifo(fifo)
    home = tmp_path / "home"
    home.mkdir()
    (home / ".asoundrc").write_text(f'pcm.!default {{\n  type file\n  slave.pcm "null"\n  file "{fifo}"\n  format "raw"\n}}\n')
    reading, taken = threading.Event(), [0]
    reading.set()

    def speaker():
        with open(fifo, "rb") as f:  # held open when it stops reading: the writer then blocks, as a hung device
            while reading.is_set():
                taken[0] += len(f.read(65536))
            time.sleep(60)

    threading.Thread(target=speaker, daemon=True).start()
    config = write_config(tmp_path, "audio:\n  backend: sounddevice\n  sample_rate_hz: 16000\n")
    process = walkaid("run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", str(long_walk),
                      env={"HOME": str(home), "ALSA_CONFIG_PATH": ""})
    try:
        wait_for_events(tmp_path, lambda ev: sum("tick" in e for e in ev) >= 3)
        assert taken[0] > 0 and events_of(tmp_path)[0] == {**events_of(tmp_path)[0], "event": "audio_open", "backend": "sounddevice"}
        reading.clear()
        stalled_at = time.time()
        wait_for_events(tmp_path, lambda ev: sum("tick" in e and e["wall_time"] > stalled_at + 2.5 for e in ev) >= 3)
        code, stderr = stop_with(process, "SIGTERM")
    finally:
        if process.poll() is None:
            process.kill()
    events = events_of(tmp_path)
    faulted = [e for e in events if "tick" in e and (e["fault"] or "").startswith("sound output lost")]
    assert faulted
    assert faulted[0]["sound"] == "fault"  # asked for at once (it is heard when an output works again)
    assert any(e.get("event") in ("audio_failed", "audio_stall") for e in events)
    ticks_after = [e for e in events if "tick" in e and e["wall_time"] > stalled_at]
    assert len(ticks_after) >= 3 * 2  # the loop kept ticking at 3 Hz through the stall
    assert code == 143 and "Traceback" not in stderr, stderr[-2000:]
    stop = events[-1]
    assert stop["event"] == "stop" and stop["stopped_by"] == "SIGTERM"
    # the device the test stopped feeding was counted lost, as a stall or a failure, as often as it was logged
    assert stop["audio_stalls"] >= sum(e.get("event") == "audio_stall" for e in events)
    assert stop["audio_failures"] >= sum(e.get("event") == "audio_failed" for e in events)
    assert stop["audio_stalls"] + stop["audio_failures"] >= 1


@pytest.mark.parametrize("how", ["raises", "blocks"])
def test_a_sound_device_that_fails_or_hangs_mid_walk_is_logged_reopened_and_sounds_the_fault(how):
    """The first device fails (or stops answering) 1 s in; the reopened one plays the fault sound in time."""
    played, events, devices = [], [], []
    first_reopen_fails = how == "raises"

    def open_device():
        if len(devices) == 1 and first_reopen_fails and not any(e["event"] == "audio_reopen_failed" for e in events):
            from walkaid.runtime.audio import AudioError

            raise AudioError("no device yet")  # one failed reopen: it is retried
        devices.append(FakeDevice(f"device {len(devices)}", played))
        return devices[-1]

    sink = GuardedSink(open_device, stall_after_s=0.5, reopen_min_s=0.1, on_event=events.append).start()
    clock = SystemClock()
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=ScriptedSource(clock), sink=sink, recover_after_s=1.0)
    threading.Timer(1.0, (devices[0].fail if how == "raises" else devices[0].block).set).start()
    try:
        loop.start(3.0, 3 * 4)
    finally:
        devices[0].release.set()
        sink.close(clock.now())
    fault_ticks = [r for r in records if r.fault]
    assert fault_ticks and fault_ticks[0].fault.startswith("sound output lost")
    fault = loop.sounds.render(Sound.FAULT, 0.0, loop.volume)
    heard = [t for name, t, samples in played if name != "device 0" and np.array_equal(samples, fault)]
    assert heard  # on the reopened device
    kinds = [e["event"] for e in events]
    assert kinds[0] == "audio_open" and ("audio_failed" if how == "raises" else "audio_stall") in kinds
    assert "audio_reopened" in kinds and (("audio_reopen_failed" in kinds) == first_reopen_fails)
    assert [r.sound for r in records].count("recovered") == 1  # once the reopened device had worked for recover_after_s
    assert len(records) == 12


def test_without_an_audible_output_run_refuses_to_start(tmp_path, stub, long_walk, monkeypatch, capsys, caplog):
    """No PortAudio, no simpleaudio, no player command: exit 2, one line; nothing written in the current folder."""
    monkeypatch.setitem(sys.modules, "sounddevice", None)
    monkeypatch.setitem(sys.modules, "simpleaudio", None)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.chdir(tmp_path)
    config = tmp_path / "c.yaml"
    config.write_text(f"logging:\n  event_log: {tmp_path / 'logs' / 'events.jsonl'}\n")
    code = main(["run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", str(long_walk)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    # the refusal alone: no error logged for the failed open beside it (a helper saw two lines)
    assert not [r for r in caplog.records if r.levelname == "ERROR" and r.name in ("walkaid.runtime.audio", "walkaid.runtime.guard")]
    assert lines[0].startswith("walkaid: error: no audible sound output (sounddevice: ") and "audio.backend: recording" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml", "logs"]  # no walkaid-audio.wav here
    events = [json.loads(line) for line in (tmp_path / "logs" / "events.jsonl").read_text().splitlines()]
    assert events[-1]["event"] == "start_failed" and "no audible sound output" in events[-1]["reason"]


# --------------------------------------------------------------------------- flapping


def run_camera(frame_times_s, seconds, p=0.9, **loop_kwargs):
    clock = VirtualClock(0.0)
    loop, records, _ = make_loop(ScriptedModel([p]), clock=clock, source=TimedSource(clock, frame_times_s), **loop_kwargs)
    loop.start(3.0, int(3 * seconds))
    return loop, records


def test_a_camera_at_about_one_frame_a_second_gives_one_fault_and_one_recovery():
    rng = np.random.default_rng(0)
    slow = np.cumsum(rng.uniform(0.8, 1.4, 20))  # ~1 frame/s for ~22 s, then 15 fps
    times = list(slow) + list(np.arange(slow[-1] + 0.2, 40.0, 1 / 15))
    loop, records = run_camera(times, 36, lost_after_s=1.0, recover_after_s=2.0)
    sounds = [(round(r.t_s, 2), r.sound) for r in records if r.sound]
    assert loop.summary.faults == 1
    assert [s for _, s in sounds if s == "recovered"] == ["recovered"]
    recovered_s = next(t for t, s in sounds if s == "recovered")
    assert slow[-1] + 2.0 <= recovered_s <= slow[-1] + 2.0 + 0.7  # good frames for recover_after_s, then at once
    faults = [t for t, s in sounds if s == "fault"]
    assert all(b - a >= 5.0 - 0.01 for a, b in zip(faults, faults[1:]))  # one fault, repeated every fault_repeat_s


def test_a_flickering_camera_gives_one_fault_and_one_recovery():
    # 1.5 s of frames, 1.3 s of nothing, for 20 s; then steady
    times = [t for t in np.arange(0.0, 40.0, 1 / 15) if t > 20.0 or (t % 2.8) < 1.5]
    loop, records = run_camera(times, 30, lost_after_s=1.0, recover_after_s=2.0)
    assert loop.summary.faults == 1 and [r.sound for r in records].count("recovered") == 1
    assert loop.summary.sounds["fault"] == len([r for r in records if r.sound == "fault"]) <= 1 + 20 // 5


def test_a_brief_gap_keeps_the_hysteresis_and_the_warning():
    """A hazard ahead and a camera with 0.8 s gaps (under lost_after_s): no fault, the warning goes on."""
    times = [t for t in np.arange(0.0, 20.0, 1 / 15) if (t % 3.0) < 2.2]
    loop, records = run_camera(times, 15, p=0.1, lost_after_s=1.0, settings=HysteresisSettings(0.45, 0.6, 0.6, 1.0),
                               scheduler_settings=SchedulerSettings(escalate_after_s=60, urgent_after_s=120))
    assert loop.summary.faults == 0 and all(r.fault is None for r in records)
    unsafe_from = next(i for i, r in enumerate(records) if r.state == "UNSAFE")
    assert records[unsafe_from].t_s <= 1.0 and all(r.state == "UNSAFE" for r in records[unsafe_from:])
    hazards = [r.t_s for r in records if r.sound == "hazard"]
    assert len(hazards) >= 15 // 2 - 1  # every hazard_repeat_s, through every gap


def test_a_slow_camera_within_lost_after_s_is_no_fault_and_still_warns():
    times = np.arange(0.0, 20.0, 1.0)  # exactly 1 frame/s, with lost_after_s raised for it
    loop, records = run_camera(times, 12, p=0.1, lost_after_s=1.5, settings=HysteresisSettings(0.45, 0.6, 0.6, 1.0))
    assert loop.summary.faults == 0 and "hazard" in [r.sound for r in records]


@pytest.mark.parametrize("problem", ["sound output lost: test", "sound output slow: 3 of the last 4 sounds started over 0.5 s late (up to 0.90 s)"])
def test_a_sound_output_fault_still_warns_of_what_fresh_frames_show(problem):
    """A slow sound output is a fault as a lost one is, and neither makes the good frames' decisions stale."""
    class FaultyOutput:
        name = "faulty"

        def __init__(self):
            self.problem, self.played = problem, []

        def play(self, samples, at_s, sound=None):
            self.played.append(sound)

        def close(self, at_s=None):
            pass

    sink = FaultyOutput()
    loop, records, _ = make_loop(ScriptedModel([0.1]), sink=sink)
    loop.start(3.0, 3 * 6)
    assert loop.summary.faults == 1 and all(r.fault == problem for r in records)
    sounds = [r.sound for r in records if r.sound]
    assert sounds[0] == "fault" and "hazard" in sounds
    assert [s.value for s in sink.played] == sounds  # the sink was told which sound each one is


def test_a_camera_loss_during_a_sound_fault_still_forgets_the_stale_judgement():
    class LostOutput:
        name, problem = "lost", "sound output lost: test"

        def play(self, samples, at_s, sound=None):
            pass

        def close(self, at_s=None):
            pass

    clock = VirtualClock(0.0)
    source = ScriptedSource(clock, dark=lambda t: 3.0 <= t < 6.0)
    model = ScriptedModel([0.1])
    loop, records, _ = make_loop(model, clock=clock, source=source, sink=LostOutput(), lost_after_s=1.0)
    loop.start(3.0, 3 * 8)
    assert loop.summary.faults == 1 and all(r.fault for r in records)
    assert records[3 * 3 - 1].state == "UNSAFE" and records[3 * 5].state == "SAFE"  # reset when the camera went
    assert model.resets == 2


# --------------------------------------------------------------------------- cameras and files


def test_a_camera_that_blocks_when_opened_is_refused_in_time_with_the_fault_sound(tmp_path):
    never = threading.Event()

    def blocking_opener(device, width_px, height_px, fps):
        never.wait(60)  # a driver that never answers
        raise RuntimeError("unreachable")

    config = parse_config(write_config(tmp_path, "camera:\n  device: 0\n  open_timeout_s: 0.5\n").read_text())
    try:
        with pytest.raises(UserError, match=r"camera 0: cannot open the camera \(opening took over 0.5 s"):
            run_live(config, opener=blocking_opener, allow_untrained=True)
    finally:
        never.set()
    assert ends_with_the_fault_sound(tmp_path / "audio.wav")
    assert events_of(tmp_path)[-1]["event"] == "start_failed"


@pytest.mark.parametrize("signal_name, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_during_a_blocked_start_up_ends_it(tmp_path, stub, signal_name, code):
    """camera.device is a FIFO nobody writes to: opening it blocks; the signal still ends the aid."""
    fifo = tmp_path / "camera.fifo"
    os.mkfifo(fifo)
    config = write_config(tmp_path, f"camera:\n  device: {fifo}\n  open_timeout_s: 60\n")
    process = walkaid("run", "--config", str(config), "--model", str(stub), "--allow-untrained")
    try:
        wait_for_events(tmp_path, lambda ev: any(e.get("event") == "audio_open" for e in ev))
        time.sleep(1.0)  # well into the model load and the blocked open
        got, stderr = stop_with(process, signal_name)
    finally:
        if process.poll() is None:
            process.kill()
    assert got == code, stderr[-2000:]
    assert "Traceback" not in stderr and f"walkaid: interrupted ({signal_name})" in stderr
    last = events_of(tmp_path)[-1]
    assert last == {"event": "start_failed", "t_s": last["t_s"], "wall_time": last["wall_time"],
                    "reason": f"interrupted ({signal_name})"}
    assert abs(last["wall_time"] - time.time()) < 600  # Unix time, to find it (found by a walk-through: none)
    assert ends_with_the_fault_sound(tmp_path / "audio.wav")  # the aid stopped: the wearer hears it (it was silent)


def write_video(path, frames, fps):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (frames[0].shape[1], frames[0].shape[0]))
    for frame in frames:
        writer.write(frame)
    writer.release()
    return path


def test_a_frozen_video_faults_in_time(tmp_path):
    video = write_video(tmp_path / "still.avi", [np.full((24, 32, 3), 90, np.uint8)] * 60, 3.0)  # 20 s of one picture
    clock = VirtualClock(0.0)
    source = VideoFileSource(video, clock, read_timeout_s=None)
    source.open()
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=source, frozen_after_s=2.0)
    loop.start(3.0, 3 * 6)
    source.close()
    fault = next(r for r in records if r.fault)
    assert fault.fault.startswith("camera lost: frozen: identical frames") and fault.sound == "fault"
    assert fault.t_s - records[0].t_s <= 2.0 + DEADLINE_S
    assert all(r.fault for r in records[records.index(fault):])  # no flapping while it stays frozen


class FreezingCamera(ScriptedSource):
    """A camera on the loop's clock whose picture stops changing while ``start_s <= t < end_s``; a
    reopen takes it away for ``reopen_s``, and the reopened one shows the same picture while frozen."""

    name = "freezing camera"

    def __init__(self, clock, start_s, end_s, reopen_s=0.5):
        super().__init__(clock)
        self.start_s, self.end_s, self.reopen_s = start_s, end_s, reopen_s

    def reopen(self, problem):
        super().reopen(problem)
        self.lost, self.problem = True, problem

    def read(self, not_before_s=None, timeout_s=0.0):
        now_s = self.clock.now()
        if self.reopened_at_s and now_s < self.reopened_at_s[-1] + self.reopen_s:
            return None
        self.lost, self.problem = False, None
        self.index += 1
        value = 99 if self.start_s <= now_s < self.end_s else self.index % 99
        return Frame(picture(value), now_s, self.index - 1)


def test_a_frozen_camera_is_one_fault_episode_one_reopen_and_one_recovery():
    """Found by a review: the camera and the loop each judged frozen frames, each with its own threshold.
    One rule (the loop's): frozen from 101 s, judged at 102 s, reopened once (the reopened camera
    shows the same picture until 102.9 s, less than another frozen_after_s), one fault, one "recovered"."""
    clock = VirtualClock(100.0)
    source = FreezingCamera(clock, start_s=100.9, end_s=102.9)
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=source, frozen_after_s=1.0, recover_after_s=2.0)
    loop.start(3.0, 3 * 8)
    assert source.reopened_at_s == pytest.approx([102.0])
    faulty = [r for r in records if r.fault]
    assert faulty[0].t_s == pytest.approx(102.0) and faulty[0].fault == "camera lost: frozen: identical frames for 1.0 s"
    assert all(r.fault.startswith("camera lost: ") for r in faulty)
    assert loop.summary.faults == 1
    assert [r.sound for r in records].count("fault") == 1 and [r.sound for r in records].count("recovered") == 1


def test_a_camera_still_frozen_after_its_reopen_is_reopened_once_per_frozen_after_s():
    clock = VirtualClock(100.0)
    source = FreezingCamera(clock, start_s=100.9, end_s=106.0)
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=source, frozen_after_s=1.0)
    loop.start(3.0, 3 * 10)
    assert source.reopened_at_s == pytest.approx([102.0, 103.0, 104.0, 105.0])
    assert loop.summary.faults == 1


def test_run_passes_frozen_detection_to_every_source(tmp_path, stub):
    video = write_video(tmp_path / "still.avi", [np.full((24, 32, 3), 90, np.uint8)] * 60, 3.0)
    config = parse_config(write_config(tmp_path, f"camera:\n  device: {video}\n  frozen_after_s: 2\n").read_text())
    config.model.path = str(stub)
    assert run_live(config, max_ticks=3 * 5, clock=VirtualClock(0.0), allow_untrained=True) == 0
    ticks = [e for e in events_of(tmp_path) if "tick" in e]
    assert any((e["fault"] or "").startswith("camera lost: frozen") and e["sound"] == "fault" for e in ticks)


def test_a_truncated_video_in_run_is_one_line_exit_2_and_the_fault_sound(tmp_path, stub, capsys):
    rng = np.random.default_rng(0)
    full = write_video(tmp_path / "full.avi", [rng.integers(0, 255, (24, 32, 3), dtype=np.uint8) for _ in range(30)], 30.0)
    cut = tmp_path / "cut.avi"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    code = main(["run", "--config", str(write_config(tmp_path)), "--model", str(stub), "--allow-untrained", "--camera", str(cut)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert "cut.avi: the video ends after" in lines[0] and "(truncated?)" in lines[0]
    assert ends_with_the_fault_sound(tmp_path / "audio.wav")
    events = events_of(tmp_path)
    assert events[-2]["event"] == "stopped" and "truncated" in events[-2]["reason"] and events[-1]["event"] == "stop"
    # the stop record says why (it said "max_loop_count": found by a fault-injection audit)
    assert events[-1]["stopped_by"].startswith("error: ") and "truncated" in events[-1]["stopped_by"]


def test_a_camera_whose_reads_hang_is_replaced_and_reported():
    class HangingCapture:
        def __init__(self, rig):
            self.rig = rig

        def isOpened(self):
            return True

        def grab(self):
            time.sleep(0.01)
            if self.rig["hang"] and self.rig["opens"] == 1:
                self.rig["release"].wait(30)  # the first device's grab never returns
            return True

        def retrieve(self):
            self.rig["n"] += 1
            return True, np.full((6, 8, 3), self.rig["n"] % 256, np.uint8)

        def release(self):
            pass

    rig = {"hang": False, "opens": 0, "n": 0, "release": threading.Event()}

    def opener(*_):
        rig["opens"] += 1
        return HangingCapture(rig)

    source = CameraSource(0, SystemClock(), fps=100.0, open_timeout_s=0.5, reconnect_min_s=0.05, opener=opener)
    source.open()
    try:
        rig["hang"] = True
        assert wait_until(lambda: source.read() is None and source._call_since_s is not None)
        assert wait_until(lambda: source.read(timeout_s=0.05) is not None, timeout_s=5.0)  # a fresh grabber, reopened
        assert rig["opens"] == 2 and source.reconnects == 1
    finally:
        rig["release"].set()
        source.close()


# --------------------------------------------------------------------------- recordings and replays


def test_a_walk_recorded_by_a_crashed_run_replays_its_prefix(tmp_path, stub, long_walk, caplog):
    config = write_config(tmp_path)
    process = walkaid("run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", str(long_walk),
                      "--record", str(tmp_path / "rec"))
    try:
        wait_for_events(tmp_path, lambda ev: sum("tick" in e for e in ev) >= 4)
        telemetry = tmp_path / "rec" / "telemetry.csv"  # a row is flushed after its frame: 3 rows, 3 frames on disk
        assert wait_until(lambda: telemetry.exists() and len(telemetry.read_text().splitlines()) > 3, 60)
    finally:
        process.kill()  # a crash: the recorder never finishes the walk
        process.wait(10)
    assert "frames: null" in (tmp_path / "rec" / "walk.yaml").read_text()
    assert main(["replay", str(tmp_path / "rec"), "--out", str(tmp_path / "out"), "--model", str(stub)]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["ticks"] >= 3 and summary["partial"] is False
    assert "the recording was not finished (crashed or killed?): replaying the" in caplog.text


@pytest.mark.parametrize("signal_name, code, reason", [("SIGINT", 130, "interrupted (Ctrl-C)"), ("SIGTERM", 143, "interrupted (SIGTERM)")])
def test_replay_stopped_by_a_signal_keeps_a_partial_replay(tmp_path, stub, long_walk, signal_name, code, reason):
    out = tmp_path / "out"
    process = walkaid("replay", str(long_walk), "--out", str(out), "--model", str(stub), "--realtime")
    try:
        assert wait_until(lambda: (out / "timeline.csv").exists() and len((out / "timeline.csv").read_text().splitlines()) > 4, 60)
        got, stderr = stop_with(process, signal_name)
    finally:
        if process.poll() is None:
            process.kill()
    assert got == code and "Traceback" not in stderr, stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True and summary["reason"] == reason and summary["ticks"] >= 4
    video = cv2.VideoCapture(str(out / "annotated.mp4"))
    assert video.isOpened() and video.read()[0]  # a finished video, not a 44-byte stub
    video.release()


def test_force_removes_only_what_replay_writes(tmp_path, stub, long_walk):
    out = tmp_path / "out"
    (out / "thumbs").mkdir(parents=True)
    (out / "thumbs" / "holiday.jpg").write_bytes(b"the user's photo")
    (out / "thumbs" / "tick-000003.jpg").write_bytes(b"an earlier replay's thumbnail")
    (out / "notes.txt").write_text("mine")
    (out / "timeline.csv").write_text("an earlier replay's timeline")
    walk = tmp_path / "short"
    with WalkWriter(walk, WalkMeta(fps=3.0, width_px=32, height_px=24), video="png") as writer:
        for i in range(6):
            writer.add(np.random.default_rng(i).integers(0, 255, (24, 32, 3), dtype=np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    assert main(["replay", str(walk), "--out", str(out), "--model", str(stub), "--force"]) == 0
    assert (out / "thumbs" / "holiday.jpg").read_bytes() == b"the user's photo" and (out / "notes.txt").read_text() == "mine"
    assert not (out / "thumbs" / "tick-000003.jpg").exists()
    assert (out / "timeline.csv").read_text().startswith("t_s,frame")


@pytest.mark.parametrize("broken", ["raises", "missing"])
def test_a_source_whose_reopen_fails_stays_a_fault_and_the_loop_keeps_ticking(broken):
    """Found by a review: the loop called ``source.reopen`` bare, so a source without it, or one whose
    reopen raised, ended the run at the first frozen frames after one fault sound."""

    class ReopenRaises(ScriptedSource):
        def reopen(self, problem):
            raise OSError("the driver said no")

    class NoReopen:  # a source of its own making, from before reopen was part of the interface
        def __init__(self, clock):
            self._inner = ScriptedSource(clock)

        def __getattr__(self, name):
            if name == "reopen":
                raise AttributeError(name)
            return getattr(self._inner, name)

    clock = VirtualClock(100.0)
    source = ReopenRaises(clock) if broken == "raises" else NoReopen(clock)
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=source, frozen_after_s=1.0)
    loop.start(3.0, 3 * 8)
    assert len(records) == 3 * 8  # every tick ran
    assert loop.summary.faults == 1 and [r.sound for r in records].count("fault") >= 2  # repeated while frozen
    assert all(r.fault.startswith("camera lost: frozen") for r in records[4:])


def test_run_refuses_the_none_backend_and_config_check_says_so(tmp_path, stub, long_walk, capsys):
    """Found by a helper: audio.backend none started a silent aid with one warning in the log."""
    config = tmp_path / "c.yaml"
    config.write_text("audio:\n  backend: none\n")
    code = main(["run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", str(long_walk)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "audio.backend none plays nothing" in lines[0], lines
    assert main(["config", "check", str(config)]) == 2
    assert "audio.backend none plays nothing: `walkaid run` does not start a silent aid" in capsys.readouterr().err


def test_no_picture_tells_a_covered_dark_or_overexposed_lens_from_a_view():
    from walkaid.data.sim.simulate import SimSettings, render_walk
    from walkaid.data.sim.generate import generate_building
    from walkaid.runtime.faults import no_picture

    rng = np.random.default_rng(0)
    noisy = lambda level: np.clip(level + rng.normal(0, 3, (256, 256, 3)), 0, 255).astype(np.uint8)  # noqa: E731
    assert "black" in no_picture(noisy(2)) and "white" in no_picture(noisy(253)) and "grey" in no_picture(noisy(128))
    assert "black" in no_picture(noisy(30))  # a dark room
    leak = np.clip(8 + np.linspace(0, 5, 640)[None, :, None] + rng.normal(0, 3, (480, 640, 3)), 0, 255).astype(np.uint8)
    assert "dark" in no_picture(leak)  # a covered lens that lets a little light in (found by a review)
    gain = np.clip(15 + rng.normal(0, 10, (240, 320, 3)), 0, 255).astype(np.uint8)
    assert "dark" in no_picture(gain)  # full gain in the dark: heavy noise on a small frame
    window = noisy(255)
    window[:, ::40] = 30  # a sunlit window, mostly clipped, and its bars: it shows something
    assert no_picture(window) is None
    settings = SimSettings(seconds=4.0)
    frames = [f.image_bgr for f in render_walk(3, settings, generate_building(3, settings.building_settings()))]
    assert len(frames) == 12 and all(no_picture(f) is None for f in frames)  # a simulated walk always shows something
    assert no_picture(noisy(128).astype(np.float32)) is None and no_picture(noisy(128)[..., 0]) is not None  # gray too


def test_an_event_log_that_would_overwrite_another_file_is_refused_by_run_and_config_check(tmp_path, stub, long_walk, capsys):
    """Found by an audit: event_log naming the config file itself appended JSON lines to it (the next
    `config check` failed on its own config), and a person's notes were rotated away."""
    config = tmp_path / "home.yaml"
    config.write_text(f"audio:\n  backend: recording\n  recording_path: {tmp_path / 'r.wav'}\nlogging:\n  event_log: {config}\n")
    before = config.read_text()
    assert main(["config", "check", str(config)]) == 2
    assert "logging.event_log" in capsys.readouterr().err
    code = main(["run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", str(long_walk),
                 "--max-ticks", "2"])
    lines = [line for line in capsys.readouterr().err.strip().splitlines() if line.startswith("walkaid: error:")]
    assert code == 2 and len(lines) == 1 and "not a walkaid event log" in lines[0]
    assert config.read_text() == before
