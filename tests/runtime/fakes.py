"""Fakes for the runtime tests: a scripted model, a scripted source, a camera that fails on cue."""

from __future__ import annotations

import ctypes.util
import os
import threading
import time
import wave

import numpy as np
import pytest

from walkaid.runtime.audio import NullSink
from walkaid.runtime.clock import VirtualClock
from walkaid.runtime.hysteresis import Hysteresis, HysteresisSettings
from walkaid.runtime.loop import Loop
from walkaid.runtime.scheduler import SchedulerSettings, Sound, WarningScheduler
from walkaid.runtime.sounds import SoundBank
from walkaid.runtime.sources import Frame


def picture(value: int, shape=(8, 8, 3)) -> np.ndarray:
    """A frame that shows something (a fixed texture over a top-to-bottom ramp, brightened by
    ``value`` % 100): the same ``value`` gives an identical frame. A uniform frame would be "no
    picture" to the loop (walkaid.runtime.faults.no_picture)."""
    ramp = np.linspace(0, 100, shape[0])[:, None, None]
    texture = np.random.default_rng(list(shape)).integers(0, 20, shape)
    return (ramp + texture + value % 100).astype(np.uint8)


def stall(monkeypatch, cls, method: str) -> threading.Event:
    """Make ``cls.method`` wait for the returned gate (at most 10 s) before it runs: storage that stalls."""
    gate, original = threading.Event(), getattr(cls, method)

    def stalled(self, *args, **kwargs):
        gate.wait(10)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cls, method, stalled)
    return gate


class ScriptedModel:
    """p from a list (one per step; the last repeats); None in the list raises (a model error)."""

    input_size, channels = 8, 3

    def __init__(self, probabilities, energies=(0.0, 0.0, 0.0), clock=None, work_s=0.0):
        self.probabilities = list(probabilities)
        self.energies = energies
        self.steps = 0
        self.resets = 0
        self.clock, self.work_s = clock, work_s

    def initial_state(self):
        self.resets += 1
        return 0

    def step(self, x, state):
        p = self.probabilities[min(self.steps, len(self.probabilities) - 1)]
        self.steps += 1
        if self.clock is not None and self.work_s:
            self.clock.advance(self.work_s)
        if p is None:
            raise RuntimeError("scripted model failure")
        return p, state + 1, self.energies


class ScriptedSource:
    """A frame on every read, except while ``dark(now_s)`` says the camera is gone."""

    name = "scripted"

    def __init__(self, clock, dark=lambda t: False, frames=None):
        self.clock = clock
        self.dark = dark
        self.frames = frames
        self.problem = None
        self.lost = False
        self.finished = False
        self.index = 0
        self.image = picture(0)
        self.reopened_at_s = []  # the loop's reopen requests (clock times)

    def open(self):
        pass

    def reopen(self, problem):
        self.reopened_at_s.append(self.clock.now())

    def read(self, not_before_s=None, timeout_s=0.0):
        if self.frames is not None and self.index >= self.frames:
            self.finished = True
            return None
        now_s = self.clock.now()
        if self.dark(now_s):
            return None
        self.index += 1
        return Frame(self.image, now_s, self.index - 1, float(self.index - 1))

    def close(self):
        pass


def make_loop(model, *, clock=None, source=None, settings=None, scheduler_settings=None, sink=None, observers=(), **kwargs):
    """A loop over fakes with a virtual clock; returns (loop, records, clock)."""
    clock = clock or VirtualClock(100.0)
    sounds = SoundBank()
    records = []
    loop = Loop(
        source=source or ScriptedSource(clock),
        model=model,
        preprocess=lambda image: image,
        hysteresis=Hysteresis(settings or HysteresisSettings(0.45, 0.6, 0.0, 0.0)),
        scheduler=WarningScheduler(scheduler_settings or SchedulerSettings(), sounds.durations_s),
        sounds=sounds,
        sink=sink or NullSink(),
        clock=clock,
        observers=[records.append, *observers],
        **kwargs,
    )
    return loop, records, clock


class FakeCapture:
    """Stands for cv2.VideoCapture; a shared :class:`CameraRig` decides when it fails."""

    def __init__(self, rig):
        self.rig = rig
        self.opened = not rig.unplugged

    def isOpened(self):
        return self.opened

    def grab(self):
        time.sleep(0.005)
        return self.opened and not self.rig.unplugged

    def retrieve(self):
        with self.rig.lock:
            self.rig.counter += 1
            image = picture(0 if self.rig.frozen else self.rig.counter, (6, 8, 3))
        return True, image

    def release(self):
        self.opened = False


class CameraRig:
    """Controls every FakeCapture it opened: unplug, freeze, count opens."""

    def __init__(self):
        self.unplugged = False
        self.frozen = False
        self.opens = 0
        self.counter = 0
        self.lock = threading.Lock()

    def opener(self, device, width_px, height_px, fps):
        self.opens += 1
        return FakeCapture(self)


def wait_until(condition, timeout_s=5.0):
    """Poll ``condition`` (real time) until true; False on timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return condition()


class TimedSource(ScriptedSource):
    """A camera whose frames arrive at the given clock times (a slow or flickering camera)."""

    def __init__(self, clock, frame_times_s):
        super().__init__(clock)
        self.frame_times_s = list(frame_times_s)
        self._next = 0

    def read(self, not_before_s=None, timeout_s=0.0):
        now_s = self.clock.now()
        newest = None
        while self._next < len(self.frame_times_s) and self.frame_times_s[self._next] <= now_s + 1e-9:
            newest = self.frame_times_s[self._next]
            self._next += 1
        if newest is None:
            return None
        self.index += 1
        return Frame(picture(self.index), newest, self.index - 1, newest)


class FakeDevice:
    """A sound output for GuardedSink: records what it plays; ``fail`` raises, ``block`` hangs its calls."""

    def __init__(self, name, played, fail=None, block=None):
        self.name = name
        self.played = played  # shared list of (device name, monotonic time, samples)
        self.fail = fail or threading.Event()
        self.block = block or threading.Event()
        self.release = threading.Event()

    def _misbehave(self):
        if self.block.is_set():
            self.release.wait(30)
        if self.fail.is_set():
            from walkaid.runtime.audio import AudioError

            raise AudioError(f"{self.name} unplugged")

    def check(self):
        self._misbehave()

    def play(self, samples, at_s):
        self._misbehave()
        self.played.append((self.name, time.monotonic(), samples))

    def close(self, at_s=None):
        self._misbehave()


def read_each_tick(source, clock: VirtualClock, ticks: int, rate_hz: float = 3.0) -> list[Frame]:
    """The frames a clock-paced source gives when read once per tick (nothing when none is due)."""
    frames = []
    for k in range(ticks):
        clock.sleep_until(k / rate_hz)
        frame = source.read()
        if frame is not None:
            frames.append(frame)
    return frames


def require_portaudio() -> None:
    """sounddevice is a required dependency: without libportaudio2 a test that needs it fails with the
    install hint, unless WALKAID_TEST_WITHOUT_PORTAUDIO=1 asks to skip it."""
    if ctypes.util.find_library("portaudio"):
        return
    reason = "libportaudio2 is not installed (apt-get install -y libportaudio2; CI installs it)"
    if os.environ.get("WALKAID_TEST_WITHOUT_PORTAUDIO") == "1":
        pytest.skip(f"{reason}; skipped as WALKAID_TEST_WITHOUT_PORTAUDIO=1 asks")
    pytest.fail(f"{reason}; sounddevice needs it (WALKAID_TEST_WITHOUT_PORTAUDIO=1 skips this test)")


def ends_with_the_fault_sound(wav_path, volume: float = 0.8) -> bool:
    """The recording's last sound is the fault sound (its samples match it: not any loud sound), then silence."""
    with wave.open(str(wav_path)) as w:
        rate = w.getframerate()
        audio = np.frombuffer(w.readframes(w.getnframes()), "<i2").reshape(-1, w.getnchannels())[:, 0] / 32767.0
    fault = SoundBank(rate).render(Sound.FAULT, 0.0, volume)[:, 0]
    loud = np.flatnonzero(np.abs(audio) > 1e-3)
    start = (loud[-1] if len(loud) else -1) - np.flatnonzero(np.abs(fault) > 1e-3)[-1]  # align the last loud samples
    tail = audio[max(start, 0): start + len(fault)]
    return start >= 0 and len(tail) == len(fault) and float(np.corrcoef(tail, fault)[0, 1]) > 0.99
