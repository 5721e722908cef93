"""Audio sinks: the recording backend against the schedule, fallback, and sounddevice via an ALSA file device."""

import json
import os
import subprocess
import sys
import textwrap
import threading
import time
import wave

import numpy as np
import pytest

from walkaid.config import AudioConfig
from walkaid.runtime.audio import AudioError, CommandSink, NullSink, RecordingSink, SoundDeviceSink
from walkaid.runtime.direction import pan_gains
from walkaid.runtime.guard import GuardedSink, LateStarts, open_sink
from walkaid.runtime.hysteresis import HysteresisSettings
from walkaid.runtime.scheduler import SchedulerSettings, Sound
from walkaid.runtime.sounds import SoundBank, render

from .fakes import FakeDevice, ScriptedModel, make_loop, require_portaudio, wait_until

RATE = 16000


def read_stereo(path):
    with wave.open(str(path)) as w:
        assert (w.getnchannels(), w.getsampwidth()) == (2, 2)
        return np.frombuffer(w.readframes(w.getnframes()), "<i2").reshape(-1, 2).astype(np.float32) / 32767, w.getframerate()


KINDS = list(Sound)


def tagged(sound):
    """A buffer its device can tell apart: the first sample is the sound's index in Sound."""
    return np.full((8, 2), KINDS.index(sound), np.float32)


def test_render_uses_constant_power_pan_and_volume():
    mono = np.ones(10, np.float32)
    for pan in (-1.0, -0.3, 0.0, 0.7, 1.0):
        out = render(mono, pan, 0.5)
        left, right = out[0]
        assert left ** 2 + right ** 2 == pytest.approx(0.25, rel=1e-5)
    assert render(mono, -1.0, 1.0)[0, 1] == pytest.approx(0.0, abs=1e-7)  # hard left: nothing right
    assert pan_gains(0.0)[0] == pytest.approx(pan_gains(0.0)[1])


def test_recording_wav_matches_the_schedule_on_a_virtual_clock(tmp_path):
    """The loop's cues, replayed through the recording backend, land at the right samples."""
    path = tmp_path / "audio.wav"
    probabilities = [0.9] * 4 + [0.1] * 12 + [0.9] * 8
    sink = RecordingSink(path, RATE, origin_s=100.0)
    loop, records, clock = make_loop(ScriptedModel(probabilities), sink=sink,
                                     scheduler_settings=SchedulerSettings(hazard_repeat_s=1.0, escalate_after_s=30, urgent_after_s=60))
    loop.sounds = SoundBank(RATE)
    loop.start(3.0, len(probabilities))
    sink.close(clock.now())
    audio, rate = read_stereo(path)
    assert rate == RATE
    cues = [(r.t_s, r.sound) for r in records if r.sound]
    assert [s for _, s in cues] == ["ready", "hazard", "hazard", "hazard", "hazard"]
    expected = np.zeros_like(audio)
    for (t, name), nxt in zip(cues, cues[1:] + [(None, None)]):
        start = round((t - 100.0) * RATE)
        sound = render(loop.sounds.samples[Sound(name)], 0.0, loop.volume)
        end = min(start + len(sound), round((nxt[0] - 100.0) * RATE) if nxt[0] is not None else len(audio))
        expected[start:end] = sound[: end - start]
    assert len(audio) >= round((cues[-1][0] - 100.0) * RATE) + len(loop.sounds.samples[Sound.HAZARD]) - 1
    assert np.abs(audio[: len(expected)] - expected[: len(audio)]).max() < 2e-4  # 16-bit quantisation only


def test_recording_cuts_off_the_current_sound_when_a_new_one_starts(tmp_path):
    sink = RecordingSink(tmp_path / "a.wav", RATE, origin_s=0.0)
    long = np.full((RATE, 2), 0.5, np.float32)
    short = np.full((RATE // 10, 2), -0.25, np.float32)
    sink.play(long, 0.0)
    sink.play(short, 0.5)
    sink.close(2.0)
    audio, _ = read_stereo(tmp_path / "a.wav")
    assert len(audio) == 2 * RATE
    assert np.allclose(audio[: RATE // 2], 0.5, atol=1e-4)
    assert np.allclose(audio[RATE // 2: RATE // 2 + RATE // 10], -0.25, atol=1e-4)
    assert np.allclose(audio[RATE // 2 + RATE // 10:], 0.0)


def test_recording_is_readable_before_close(tmp_path):
    sink = RecordingSink(tmp_path / "a.wav", RATE, origin_s=0.0)
    sink.play(np.full((100, 2), 0.5, np.float32), 0.0)
    sink.play(np.full((100, 2), 0.5, np.float32), 1.0)  # writes the first second
    audio, _ = read_stereo(tmp_path / "a.wav")  # as a crash would leave it
    assert len(audio) == RATE
    sink.close()


def test_recording_never_overwrites_a_file(tmp_path):
    path = tmp_path / "a.wav"
    path.write_bytes(b"the wearer's earlier recording")
    with pytest.raises(AudioError, match="already exists"):
        RecordingSink(path, RATE)
    assert path.read_bytes() == b"the wearer's earlier recording"


def test_the_default_recording_is_a_new_file_outside_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("WALKAID_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    first = open_sink(AudioConfig(backend="recording", sample_rate_hz=RATE), origin_s=0.0)
    second = open_sink(AudioConfig(backend="recording", sample_rate_hz=RATE), origin_s=0.0)
    for sink in (first, second):
        sink.play(np.full((100, 2), 0.5, np.float32), 0.0)
        sink.close(1.0)
    files = sorted((tmp_path / "cache" / "audio").iterdir())
    assert len(files) == 2 and all(read_stereo(f)[0].shape == (RATE, 2) for f in files)
    assert not list(tmp_path.glob("*.wav"))


def test_no_audible_backend_is_an_error_naming_each_one(monkeypatch, tmp_path):
    """Without PortAudio, simpleaudio or a player command nothing is silently recorded instead."""
    monkeypatch.setitem(sys.modules, "sounddevice", None)  # import fails as without PortAudio
    monkeypatch.setitem(sys.modules, "simpleaudio", None)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(AudioError) as err:
        open_sink(AudioConfig(), origin_s=0.0)
    message = str(err.value)
    assert message.startswith("no audible sound output")
    for name in ("sounddevice:", "simpleaudio:", "command: no player command on PATH (tried aplay, paplay, pw-play)"):
        assert name in message


FAKE_PLAYER = """#!/bin/sh
# a player command: records what it was asked to play, or fails like a player without a sound card
if [ -e "{fail}" ]; then exit 1; fi
if [ -e "{hang}" ]; then exec /bin/sleep 600; fi
n=$(/bin/ls "{out}" | /usr/bin/wc -l)
/bin/cp "$1" "{stage}/$$.part" && /bin/mv "{stage}/$$.part" "{out}/$n.wav"  # only whole files appear in out
"""


def fake_player(tmp_path, name="aplay"):
    bin_dir, out = tmp_path / "bin", tmp_path / "played"
    bin_dir.mkdir()
    out.mkdir()
    player = bin_dir / name
    player.write_text(FAKE_PLAYER.format(out=out, stage=tmp_path, fail=tmp_path / "fail", hang=tmp_path / "hang"))
    player.chmod(0o755)
    return bin_dir, out


def test_a_player_command_is_the_last_audible_fallback(monkeypatch, tmp_path, caplog):
    bin_dir, played = fake_player(tmp_path, "pw-play")
    monkeypatch.setitem(sys.modules, "sounddevice", None)
    monkeypatch.setitem(sys.modules, "simpleaudio", None)
    monkeypatch.setenv("PATH", str(bin_dir))
    events = []
    sink = open_sink(AudioConfig(sample_rate_hz=RATE), origin_s=0.0, on_event=events.append)
    assert sink.name == "command pw-play" and events == [{"event": "audio_open", "backend": "command pw-play"}]
    # found by an audit: a named device that did not open gave way to another output without a word
    assert "sound outputs failed (sounddevice: " in caplog.text and "playing through command pw-play instead" in caplog.text
    sink.play(np.full((RATE // 10, 2), 0.5, np.float32), 0.0)
    assert wait_until(lambda: len(list(played.iterdir())) == 2)
    sink.close(1.0)
    files = sorted(played.iterdir(), key=lambda f: int(f.stem))
    assert len(files) == 2  # the 50 ms probe at open, then the sound
    assert read_stereo(files[0])[0].shape == (RATE // 20, 2) and not read_stereo(files[0])[0].any()
    sound, rate = read_stereo(files[1])
    assert rate == RATE and sound.shape == (RATE // 10, 2) and np.allclose(sound, 0.5, atol=1e-4)


def test_the_open_event_is_logged_before_open_returns():
    """A slow event log still sees "audio_open" before the caller goes on (it once raced the worker)."""
    events = []

    def slow_log(event):
        time.sleep(0.3)
        events.append(event)

    sink = open_sink(AudioConfig(backend="none", sample_rate_hz=RATE), origin_s=0.0, on_event=slow_log)
    try:
        assert events == [{"event": "audio_open", "backend": sink.name}]
    finally:
        sink.close(0.0)


def test_a_loss_that_heals_before_the_loop_looks_is_still_reported_once():
    """A device that fails and is reopened between two ticks is a fault of that tick, not nothing."""
    played, devices = [], []

    def open_device():
        devices.append(FakeDevice(f"device {len(devices)}", played))
        return devices[-1]

    events = []
    sink = GuardedSink(open_device, reopen_min_s=0.01, check_every_s=0.01, on_event=events.append).start()
    try:
        assert sink.problem is None
        devices[0].fail.set()
        assert wait_until(lambda: "audio_reopened" in [e["event"] for e in events])
        assert wait_until(lambda: sink._problem is None)  # healed: a call to the reopened device went through
        assert sink.problem == "sound output lost: device 0 unplugged"  # the first read after it: reported
        assert sink.problem is None  # and only once
    finally:
        sink.close(0.0)


def test_a_device_slower_than_the_loop_plays_what_is_due_now_not_a_backlog():
    """Found by a helper: a device taking 0.45 s a call (under the 0.5 s stall limit) played every sound
    first-in first-out, each later than the last: warnings came 2.7 s late after 10 s, and nothing said so."""
    started = []

    class SlowDevice:
        name = "slow"

        def play(self, samples, at_s):
            started.append((at_s, time.monotonic()))
            time.sleep(0.45)

        def close(self, at_s=None):
            pass

    events = []
    sink = GuardedSink(SlowDevice, stall_after_s=2.0, on_event=events.append).start()  # slow, never a stall
    try:
        for _ in range(15):  # a sound every 0.2 s for 3 s, each tagged with when it was queued
            sink.play(np.zeros((RATE // 10, 2), np.float32), time.monotonic())
            time.sleep(0.2)
        assert wait_until(lambda: started and time.monotonic() - started[-1][1] > 0.5, timeout_s=10.0)
    finally:
        sink.close(None)
    late_s = [began - queued for queued, began in started]
    assert max(late_s) < GuardedSink.LATE_S + 0.45 + 0.5  # never more than about one call behind
    assert "audio_behind" in [e["event"] for e in events] and len(started) < 15
    assert not (sink.problem or "").startswith("sound output lost")  # slow, not lost: no call stalled


def test_late_starts_make_the_output_slow_at_three_of_four_and_only_four_on_time_in_a_row_end_it():
    late = LateStarts(0.5, late_of=3, window=4)
    assert [late.update(s) is not None for s in (0.9, 0.1, 0.9, 0.1, 0.9, 0.1)] == [False] * 6  # one in two: not slow
    assert late.update(0.9) is None  # two of the last four
    assert late.update(0.7) == "sound output slow: 3 of the last 4 sounds started over 0.5 s late (up to 0.90 s)"
    # Found by a review: one sound on time ended the fault, so a device late for three sounds in four
    # flapped between "slow" and "recovered" while nothing about it changed.
    assert all(late.update(s) is not None for s in (0.1, 0.9, 0.9, 0.1, 0.9, 0.9, 0.1))
    assert [late.update(0.5) is None for _ in range(4)] == [False, False, True, True]  # 0.5 s is on time
    with pytest.raises(ValueError):
        LateStarts(0.5, late_of=5, window=4)


def test_a_device_just_under_the_stall_limit_is_a_fault_until_its_sounds_start_on_time():
    """Found by a helper: a device whose every call took just under stall_after_s played every warning
    that late, and the wearer was never told."""
    played, slow = [], threading.Event()
    slow.set()

    class JustUnderTheStallLimit:
        name = "just under"

        def play(self, samples, at_s):
            if slow.is_set():
                time.sleep(GuardedSink.LATE_S + 0.2)  # stall_after_s is 2 s: never a stall
            played.append(samples)

        def close(self, at_s=None):
            pass

    events = []
    sink = GuardedSink(JustUnderTheStallLimit, stall_after_s=2.0, on_event=events.append).start()
    try:
        for n in range(1, GuardedSink.LATE_OF + 1):  # one at a time: no backlog, each call just slow
            sink.play(tagged(Sound.HAZARD), 0.0, Sound.HAZARD)
            assert wait_until(lambda: sink.late_starts == n)
        assert wait_until(lambda: [e["event"] for e in events] == ["audio_open", "audio_slow"])
        assert (sink.problem or "").startswith("sound output slow: 3 of the last 3 sounds started over 0.5 s late")
        slow.clear()
        for n in range(GuardedSink.LATE_WINDOW):  # on time, one at a time: slow until the whole window is
            assert sink.problem is not None
            sink.play(tagged(Sound.FAULT), 0.0, Sound.FAULT)
            assert wait_until(lambda: len(played) == GuardedSink.LATE_OF + n + 1)
        assert wait_until(lambda: events[-1]["event"] == "audio_on_time")
        assert sink.problem is None
    finally:
        sink.close(None)
    assert sink.stalls == 0 and len(played) == GuardedSink.LATE_OF + GuardedSink.LATE_WINDOW


class GatedDevice:
    """A device whose first play call waits for ``gate``; it records the kind of every sound it plays."""

    name = "gated"

    def __init__(self, played, gate):
        self.played, self.gate = played, gate

    def play(self, samples, at_s):
        if not self.played:
            self.gate.wait(30)
        self.played.append(KINDS[int(samples[0, 0])])

    def close(self, at_s=None):
        pass


@pytest.mark.parametrize("backlog, heard", [
    ([Sound.FAULT, Sound.ALIVE], Sound.FAULT),  # the late one itself was the most important
    ([Sound.ALIVE, Sound.HAZARD, Sound.RECOVERED], Sound.HAZARD),
    ([Sound.HAZARD, Sound.URGENT], Sound.URGENT),  # equals: the newest
])
def test_a_late_backlog_gives_way_to_its_most_important_sound(backlog, heard):
    """Found by a helper: a late backlog gave way to the newest sound, so a fault sound was dropped for an alive tick."""
    played, gate = [], threading.Event()
    sink = GuardedSink(lambda: GatedDevice(played, gate), stall_after_s=30.0).start()
    try:
        sink.play(tagged(Sound.READY), 0.0, Sound.READY)  # the device takes this one and hangs (under the stall limit)
        assert wait_until(lambda: sink._busy is not None and sink._busy[2] == "play")
        for sound in backlog:
            sink.play(tagged(sound), 0.0, sound)
        time.sleep(GuardedSink.LATE_S + 0.1)  # the backlog is now late
        gate.set()
        assert wait_until(lambda: len(played) >= 2)
    finally:
        sink.close(None)
    assert played == [Sound.READY, heard]  # the rest of the backlog was dropped


def _a_device_gone_until_reopen():
    """A GuardedSink whose device has just failed and opens again only once ``reopen`` is set:
    (sink, what the devices played, the sink's events, reopen)."""
    played, devices, reopen = [], [], threading.Event()

    def open_device():
        if devices:
            reopen.wait(30)
        devices.append(FakeDevice(f"device {len(devices)}", played))
        return devices[-1]

    events = []
    sink = GuardedSink(open_device, reopen_min_s=0.01, check_every_s=0.01, on_event=events.append).start()
    devices[0].fail.set()
    assert wait_until(lambda: "audio_failed" in [e["event"] for e in events])
    return sink, played, events, reopen


def test_a_reopened_device_plays_the_most_important_sound_queued_while_it_was_gone():
    sink, played, events, reopen = _a_device_gone_until_reopen()
    try:
        for sound in (Sound.HAZARD, Sound.FAULT, Sound.ALIVE):
            sink.play(tagged(sound), 0.0, sound)
        reopen.set()
        assert wait_until(lambda: played)
    finally:
        sink.close(None)
    assert [KINDS[int(samples[0, 0])] for _, _, samples in played] == [Sound.FAULT]  # not the newest, the alive tick


def test_a_sound_queued_longer_than_stale_s_while_the_device_was_gone_is_not_played_late(monkeypatch):
    """Found by a test-honesty audit: no test failed when the STALE_S filter was dropped (a warning for a
    hazard long passed would play when the device came back)."""
    monkeypatch.setattr(GuardedSink, "STALE_S", 0.2)
    sink, played, events, reopen = _a_device_gone_until_reopen()
    try:
        sink.play(tagged(Sound.HAZARD), 0.0, Sound.HAZARD)
        time.sleep(0.4)  # longer than STALE_S
        reopen.set()
        assert wait_until(lambda: "audio_reopened" in [e["event"] for e in events])
        time.sleep(0.2)  # what the reopened device would play, it plays at once
        sink.play(tagged(Sound.FAULT), 0.0, Sound.FAULT)  # a sound of now still plays
        assert wait_until(lambda: played)
    finally:
        sink.close(None)
    assert [KINDS[int(samples[0, 0])] for _, _, samples in played] == [Sound.FAULT]


def test_a_player_command_that_fails_is_refused_at_open(monkeypatch, tmp_path):
    bin_dir, _ = fake_player(tmp_path)
    (tmp_path / "fail").touch()
    monkeypatch.setenv("PATH", str(bin_dir))
    with pytest.raises(AudioError, match="the player failed"):
        CommandSink(RATE)


def test_a_player_commands_sound_files_go_with_it_even_unclosed(monkeypatch, tmp_path):
    """Found by a walk-through: a close cut short (Ctrl-C pressed again) left /tmp/walkaid-sound-* folders behind."""
    import gc

    bin_dir, _ = fake_player(tmp_path, "pw-play")
    monkeypatch.setenv("PATH", str(bin_dir))
    closed = CommandSink(RATE)
    assert closed._dir.is_dir()
    closed.close()
    dropped = CommandSink(RATE)
    folders = [closed._dir, dropped._dir]
    del dropped  # never closed
    gc.collect()
    assert not any(f.exists() for f in folders)


def test_a_player_command_that_hangs_is_a_failure(monkeypatch, tmp_path):
    """Found by an audit: aplay waiting for a device another program holds heard nothing, and no fault was raised."""
    bin_dir, _ = fake_player(tmp_path, "pw-play")
    monkeypatch.setenv("PATH", str(bin_dir))
    monkeypatch.setattr(CommandSink, "HANG_AFTER_S", 0.3)
    sink = CommandSink(RATE)
    try:
        (tmp_path / "hang").touch()
        sink.play(np.full((RATE // 10, 2), 0.5, np.float32), 0.0)
        sink.check()  # not yet: the sound may still be playing
        time.sleep(0.5)
        with pytest.raises(AudioError, match=r"has not finished a 0.10 s sound in \d+\.\d s \(it hangs"):
            sink.check()
    finally:
        sink.close()


def test_a_player_command_that_hangs_while_a_hazard_repeats_is_a_failure(monkeypatch, tmp_path):
    """Found by a review: each repeat stopped the hung player before the check could see it (every 1 s, 0.42 s sounds)."""
    bin_dir, _ = fake_player(tmp_path, "pw-play")
    monkeypatch.setenv("PATH", str(bin_dir))
    monkeypatch.setattr(CommandSink, "OVERRUN_S", 0.05)
    sink = CommandSink(RATE)
    hazard = np.full((RATE // 10, 2), 0.5, np.float32)
    try:
        sink.play(hazard, 0.0)
        time.sleep(0.3)
        sink.play(hazard, 0.3)  # the player had finished: fine
        (tmp_path / "hang").touch()
        sink.play(hazard, 0.6)
        time.sleep(0.3)
        sink.check()  # the check's own limit is not reached
        sink.play(hazard, 0.9)  # one player ran on: perhaps a slow start
        time.sleep(0.3)
        with pytest.raises(AudioError, match="2 players in a row were still running"):
            sink.play(hazard, 1.2)
    finally:
        sink.close()


# --------------------------------------------------------------------------- sounddevice via ALSA


SOUNDDEVICE_SCRIPT = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    from walkaid.runtime.audio import SoundDeviceSink
    rate = 16000
    sink = SoundDeviceSink(rate, block_frames=1024)
    played = []
    for samples in (np.full((rate // 2, 2), [0.25, -0.5], np.float32), np.full((rate // 4, 2), [0.125, 0.125], np.float32)):
        sink.play(samples, 0.0)
        deadline = time.monotonic() + 5
        while not sink.idle and time.monotonic() < deadline:
            time.sleep(0.001)
        played.append(sink.idle)
    sink.close()  # at once: the null device is not paced, it writes silence as fast as it can
    print(json.dumps({"latency_s": sink.output_latency_s, "played": played}))
    """
)


def test_sounddevice_plays_what_it_was_given_through_one_stream(tmp_path):
    """sounddevice in a subprocess whose ALSA default PCM is a file over the null device.

    The null device consumes samples as fast as the callback supplies them (no real-time
    pacing), so this checks the plumbing and the samples, not timing; interruption is
    checked on the callback itself below. sounddevice is a required dependency: without
    libportaudio2 this fails with the install hint, unless WALKAID_TEST_WITHOUT_PORTAUDIO=1.
    """
    require_portaudio()
    raw = tmp_path / "played.raw"
    home = tmp_path / "home"
    home.mkdir()
    (home / ".asoundrc").write_text(
        f'pcm.!default {{\n  type file\n  slave.pcm "null"\n  file "{raw}"\n  format "raw"\n}}\n'
    )
    env = {**os.environ, "HOME": str(home)}
    env.pop("ALSA_CONFIG_PATH", None)
    done = subprocess.run([sys.executable, "-c", SOUNDDEVICE_SCRIPT], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["played"] == [True, True] and report["latency_s"] >= 0
    data = np.frombuffer(raw.read_bytes(), np.float32).reshape(-1, 2)  # what ALSA was given
    raw.unlink()
    loud = data[np.abs(data).sum(axis=1) > 0]
    assert len(loud) == 16000 // 2 + 16000 // 4  # every sample of both sounds, once
    assert np.array_equal(loud[: 16000 // 2], np.tile([0.25, -0.5], (16000 // 2, 1)).astype(np.float32))
    assert np.array_equal(loud[16000 // 2:], np.full((16000 // 4, 2), 0.125, np.float32))


class FakeStream:
    latency = 0.01
    active = True

    def __init__(self, **kwargs):
        self.callback = kwargs["callback"]

    def start(self):
        pass

    def stop(self):
        self.active = False

    def close(self):
        pass


def test_sounddevice_callback_interrupts_without_overlap(monkeypatch):
    """The stream callback switches to the new sound at once, from its start, never mixing."""
    import types

    monkeypatch.setitem(sys.modules, "sounddevice", types.SimpleNamespace(OutputStream=FakeStream))
    sink = SoundDeviceSink(16000, block_frames=4)
    callback = sink._stream.callback
    out = np.empty((4, 2), np.float32)
    callback(out, 4, None, None)
    assert not out.any()  # silence before any sound
    sink.play(np.full((10, 2), 1.0, np.float32), 0.0)
    callback(out, 4, None, None)
    assert np.all(out == 1.0)
    sink.play(np.arange(12, dtype=np.float32).reshape(6, 2), 0.1)  # interrupts after 4 of 10 samples
    callback(out, 4, None, None)
    assert np.array_equal(out, np.arange(8, dtype=np.float32).reshape(4, 2))
    callback(out, 4, None, None)
    assert np.array_equal(out[:2], np.arange(8, 12, dtype=np.float32).reshape(2, 2)) and not out[2:].any()
    callback(out, 4, None, None)
    assert not out.any() and sink.idle  # the interrupted sound never resumes
    sink._stream.active = False
    with pytest.raises(AudioError):
        sink.play(np.zeros((4, 2), np.float32), 0.2)  # a dead stream is reported, so the chain falls back


def test_an_output_that_never_opens_is_refused_naming_the_stall(monkeypatch):
    never = __import__("threading").Event()
    monkeypatch.setattr(GuardedSink, "OPEN_S", 0.2)
    try:
        with pytest.raises(AudioError, match=r"the device's open call has not returned for \d+\.\d s \(stalled\)"):
            GuardedSink(lambda: never.wait(30)).start(timeout_s=5.0)
    finally:
        never.set()


@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")  # an "Exception ignored" fails it
def test_a_recording_that_fails_mid_write_closes_quietly(tmp_path, monkeypatch, caplog):
    """Found by an audit: on a full disk replay ended with "Exception ignored in Wave_write.__del__ ... flush of
    closed file" after its error line."""
    import gc

    from walkaid.runtime.audio import AudioError, RecordingSink

    sink = RecordingSink(tmp_path / "a.wav", 8000, origin_s=0.0)

    def full(data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(sink._wav, "writeframes", full)
    with pytest.raises(AudioError, match="No space left on device"):
        sink.play(np.zeros((80, 2), np.float32), 1.0)
    sink.close(2.0)
    assert "incomplete: No space left on device" in caplog.text
    del sink
    gc.collect()


def test_a_device_that_will_not_reopen_is_tried_ever_less_often():
    """Found by a test-honesty audit: no test failed when the reopen backoff stopped doubling (a broken device
    hammered every reopen_min_s, with a stuck thread behind each try)."""
    attempts, played = [], []
    first = FakeDevice("device 0", played)

    def open_device():
        attempts.append(time.monotonic())
        if len(attempts) == 1:
            return first
        raise AudioError("still unplugged")

    sink = GuardedSink(open_device, reopen_min_s=0.05, reopen_max_s=0.4, check_every_s=0.01).start()
    try:
        first.fail.set()
        assert wait_until(lambda: len(attempts) >= 7, 10.0)
    finally:
        sink.close(0.0)
    gaps = np.diff(attempts[1:7])
    # 0.05 s, then doubling to reopen_max_s (lower bounds: a loaded machine only makes the gaps longer)
    assert all(gap >= 0.9 * least for gap, least in zip(gaps[1:], (0.1, 0.2, 0.4, 0.4))), gaps
    assert gaps[-1] < 0.4 + 1.0  # and no longer than the maximum (with a second of slack)


@pytest.mark.parametrize("first, order", [(None, ["sounddevice", "simpleaudio", "command"]),
                                          ("command", ["command", "sounddevice", "simpleaudio"]),
                                          ("simpleaudio", ["simpleaudio", "sounddevice", "command"])])
def test_the_backend_the_config_names_is_tried_first_then_the_others(monkeypatch, first, order):
    """Found by a test-honesty audit: no test failed when audio.backend no longer moved its backend to the front."""
    import walkaid.runtime.audio as audio
    from walkaid.runtime.audio import audible_chain

    tried = []

    def refusing(name):
        def make(*args, **kwargs):
            tried.append(name)
            raise AudioError(f"{name} is not here")
        return make

    for name, cls in (("sounddevice", "SoundDeviceSink"), ("simpleaudio", "SimpleAudioSink"), ("command", "CommandSink")):
        monkeypatch.setattr(audio, cls, refusing(name))
    with pytest.raises(AudioError, match="no audible sound output") as raised:
        audible_chain(AudioConfig(), first)()
    assert tried == order and str(raised.value).index(order[0]) < str(raised.value).index(order[1])
