"""walkaid run from the command line: start-up errors (exit 2, one line, fault sound) and a full run."""

import json
import time
import wave
from collections import Counter

import numpy as np
import pytest

from walkaid.cli import main
from walkaid.data.walk import WalkMeta, open_walk
from walkaid.data.walk_writer import WalkWriter

from .fakes import ends_with_the_fault_sound


@pytest.fixture
def config(tmp_path):
    path = tmp_path / "walkaid.yaml"
    path.write_text(
        f"audio:\n  backend: recording\n  recording_path: {tmp_path / 'audio.wav'}\n"
        f"logging:\n  event_log: {tmp_path / 'events.jsonl'}\n"
    )
    return path


def error_lines(capsys):
    return [line for line in capsys.readouterr().err.splitlines() if line.startswith("walkaid:")]


def fault_was_played(tmp_path):
    return ends_with_the_fault_sound(tmp_path / "audio.wav")  # the fault sound's samples, not any loud sound


def test_missing_model_exits_2_with_one_line_and_the_fault_sound(tmp_path, config, capsys):
    code = main(["run", "--config", str(config), "--model", str(tmp_path / "missing.pt"), "--camera", "0"])
    lines = error_lines(capsys)
    assert code == 2 and len(lines) == 1 and "missing.pt" in lines[0] and "walkaid export" in lines[0]
    assert fault_was_played(tmp_path)


def test_bad_camera_exits_2_with_one_line(tmp_path, config, stub, capsys):
    code = main(["run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", "/dev/video-none"])
    lines = error_lines(capsys)
    assert code == 2 and len(lines) == 1 and "camera /dev/video-none" in lines[0]
    assert fault_was_played(tmp_path)


def test_bad_config_exits_2(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("audio:\n  volume: 3\n")
    assert main(["run", "--config", str(path)]) == 2
    assert "audio.volume" in capsys.readouterr().err


def test_run_on_a_recorded_walk_logs_records_and_plays(tmp_path, config, stub, caplog):
    rng = np.random.default_rng(0)
    with WalkWriter(tmp_path / "walk", WalkMeta(fps=3.0, width_px=64, height_px=48), video="png") as writer:
        for i in range(4):
            writer.add(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    code = main(["run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", str(tmp_path / "walk"),
                 "--record", str(tmp_path / "rec")])
    assert code == 0
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert [e["event"] for e in events[:2]] == ["audio_open", "start"] and events[-1]["event"] == "stop"
    assert events[0]["backend"] == events[1]["audio"] == "recording"  # the backend in use is logged
    # where the log is, said at start (found by a README walk-through: only the config's comment said it)
    assert f"events logged to {tmp_path / 'events.jsonl'}" in caplog.text
    assert abs(events[1]["wall_time"] - time.time()) < 600  # the start in Unix time, to find a fault the wearer heard
    ticks = [e for e in events if "tick" in e]
    assert [e["frame"] for e in ticks if e["frame"] is not None] == [0, 1, 2, 3]
    assert ticks[0]["sound"] == "ready" and all(0 <= e["p"] <= 1 for e in ticks if e["p"] is not None)
    # the stop event counts every sound played, the fault sound at the stop too (found by a probe: it left it out)
    played = Counter(e["sound"] for e in ticks if e["sound"])
    assert events[-1]["sounds"] == {**played, "fault": played["fault"] + 1}
    assert len(open_walk(tmp_path / "rec")) == 4
    # the fault sound at the stop is in the recording's sounds.csv too (found by a walk-through: only the event log had it)
    import csv

    with open(tmp_path / "rec" / "sounds.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["sound"]]
    assert Counter(r["sound"] for r in rows) == events[-1]["sounds"]
    assert rows[-1]["sound"] == "fault" and rows[-1]["frame"] == "" and rows[-1]["fault"].startswith("stopped: ")
    with wave.open(str(tmp_path / "audio.wav")) as w:
        assert w.getnframes() > 0


def test_run_on_a_recorded_walk_reads_it_through_the_walks_own_circle(tmp_path, config, stub, caplog):
    """Found by a walk-through: run on a walk read it through the config's circle and replay through the walk's,
    so the same walk sounded differently in the two (0.5 px apart: the walk's 128 against the default 127.5)."""
    import logging

    from walkaid.data.walk import CameraModel, read_meta

    rng = np.random.default_rng(0)
    meta = WalkMeta(fps=3.0, width_px=64, height_px=48, camera=CameraModel(cx_px=30.0, cy_px=22.0, radius_px=20.0))
    with WalkWriter(tmp_path / "walk", meta, video="png") as writer:
        for i in range(3):
            writer.add(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    config.write_text(config.read_text() + "fisheye:\n  radius_px: 10\n")
    with caplog.at_level(logging.INFO, logger="walkaid.data.fisheye"):
        assert main(["run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera",
                     str(tmp_path / "walk"), "--record", str(tmp_path / "rec")]) == 0
    assert "read through the camera the walk records, not the config's fisheye.radius_px 10.0 (the walk's: 20.0)" in caplog.text
    camera = read_meta(tmp_path / "rec").camera  # recorded through the circle it was read through
    assert (camera.cx_px, camera.cy_px, camera.radius_px) == (30.0, 22.0, 20.0)


def test_help_explains_the_command(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--help"])
    out = capsys.readouterr().out
    assert exit_info.value.code == 0
    for option in ("--config", "--record", "--model", "--camera", "--max-ticks"):
        assert option in out


@pytest.mark.parametrize("signal_name", ["SIGTERM", "SIGINT"])
def test_signal_stops_cleanly_flushing_log_and_recording(tmp_path, config, stub, signal_name):
    import os
    import signal
    import subprocess
    import sys
    import time

    rng = np.random.default_rng(1)
    with WalkWriter(tmp_path / "walk", WalkMeta(fps=3.0, width_px=32, height_px=24), video="png") as writer:
        for i in range(300):  # 100 s: far longer than the test waits
            writer.add(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    events = tmp_path / "events.jsonl"
    process = subprocess.Popen(
        [sys.executable, "-m", "walkaid", "run", "--config", str(config), "--model", str(stub), "--allow-untrained",
         "--camera", str(tmp_path / "walk"), "--record", str(tmp_path / "rec")],
        stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not events.exists() or events.read_text().count('"tick"') < 3):
            time.sleep(0.1)
        assert events.exists(), "the run never started"
        process.send_signal(getattr(signal, signal_name))
        code = process.wait(timeout=30)
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
    stderr = process.stderr.read()
    assert code == {"SIGINT": 130, "SIGTERM": 143}[signal_name], stderr[-2000:]
    assert "Traceback" not in stderr
    lines = [json.loads(line) for line in events.read_text().splitlines()]
    assert lines[-1]["event"] == "stop" and lines[-1]["stopped_by"] == signal_name
    walk = open_walk(tmp_path / "rec")  # finished: frame count written, no allow_incomplete needed
    framed_ticks = [e for e in lines if "tick" in e and e["frame"] is not None]
    assert len(walk) == len(framed_ticks) >= 3 and len(walk) < 300


def test_a_record_folder_that_cannot_be_made_is_refused_before_anything_opens(tmp_path, config, stub, capsys):
    """It used to start and log "recording stopped": the guided walk meant for adapt was lost."""
    (tmp_path / "a-file").write_text("kept")
    code = main(["run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", "0", "--record", str(tmp_path / "a-file" / "rec")])
    lines = error_lines(capsys)
    assert code == 2 and len(lines) == 1 and "--record" in lines[0] and "a-file is a file" in lines[0]
    assert (tmp_path / "a-file").read_text() == "kept"
    # found by a review: --record '' recorded nothing, without a word
    assert main(["run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", "0", "--record", ""]) == 2
    assert error_lines(capsys) == ["walkaid: error: --record '': empty; name the folder to record the walk in"]


def test_the_default_event_log_is_in_the_cache_not_the_current_folder(tmp_path, monkeypatch):
    from walkaid.config import WalkaidConfig
    from walkaid.resources import cache_dir
    from walkaid.runtime.events import event_log_path

    monkeypatch.chdir(tmp_path)
    assert event_log_path(WalkaidConfig().logging.event_log) == cache_dir() / "walkaid-events.jsonl"
    assert event_log_path("logs/mine.jsonl").as_posix() == "logs/mine.jsonl"  # a path named is a path



def test_a_model_the_camera_cannot_feed_is_refused_in_one_line(tmp_path, config, capsys):
    """A 4-channel (RGB-D) model used to start, then fail every tick with a traceback, and exit 0."""
    from .stub_model import write_stub_model

    rgbd = write_stub_model(tmp_path / "rgbd.pt", input_size=32, channels=4)
    assert main(["run", "--config", str(config), "--model", str(rgbd), "--camera", "0"]) == 2
    lines = error_lines(capsys)
    assert len(lines) == 1 and "reads 4 channels; the aid feeds 3 (one lens) or 6 (a stereo pair)" in lines[0]


def test_an_untrained_model_is_refused_for_walking(tmp_path, config, stub, capsys):
    """`walkaid export --untrained` makes plumbing-test models: a wearer never walks with one."""
    assert main(["run", "--config", str(config), "--model", str(stub), "--camera", "0"]) == 2
    lines = error_lines(capsys)
    assert len(lines) == 1 and "an UNTRAINED model" in lines[0] and "--allow-untrained" in lines[0]
    assert fault_was_played(tmp_path)  # the wearer hears that it did not start


@pytest.mark.parametrize("where", ["python", "native", "python, Ctrl-C pressed again and again"])
def test_a_signal_while_a_tick_hangs_still_ends_the_run_with_the_fault_and_the_stop_record(tmp_path, config, stub, where):
    """Found by a fault-injection audit: with the model stuck for good, SIGTERM logged "stopping" and the
    process never ended (the loop stops between ticks; a second SIGTERM was ignored): a supervisor had
    to SIGKILL it, and the event log lost its stop record. A review then found that a hang in native
    code (a deadlocked mutex, the interpreter lock released) kept even the signal's Python handler
    from running."""
    import os
    import signal
    import subprocess
    import sys
    import time

    rng = np.random.default_rng(1)
    with WalkWriter(tmp_path / "walk", WalkMeta(fps=3.0, width_px=32, height_px=24), video="png") as writer:
        for i in range(300):
            writer.add(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    events = tmp_path / "events.jsonl"
    native = "libc.pthread_mutex_lock(mutex); libc.pthread_mutex_lock(mutex)"  # never returns
    hang = native if where == "native" else "threading.Event().wait()"
    hanging = (
        "import ctypes, sys, threading\n"
        "import walkaid.runtime.model as m\n"
        "libc, mutex = ctypes.CDLL(None), ctypes.create_string_buffer(64)  # a default mutex: all zero\n"
        "load = m.load_model\n"
        "def load_hanging(*a, **k):\n"
        "    model = load(*a, **k); step = model.step; n = [0]\n"
        "    def stuck(x, state):\n"
        "        n[0] += 1\n"
        f"        if n[0] > 3: {hang}\n"
        "        return step(x, state)\n"
        "    model.step = stuck\n"
        "    return model\n"
        "m.load_model = load_hanging\n"
        "from walkaid.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    process = subprocess.Popen(
        [sys.executable, "-c", hanging, "run", "--config", str(config), "--model", str(stub), "--allow-untrained",
         "--camera", str(tmp_path / "walk"), "--record", str(tmp_path / "rec")], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not events.exists() or events.read_text().count('"tick"') < 3):
            time.sleep(0.1)
        time.sleep(1.0)  # the fourth step is stuck by now
        process.send_signal(signal.SIGTERM)
        if "again" in where:  # while the run closes down (from 5 s on): found by a review to cut it short
            time.sleep(5.1)
            for _ in range(6):
                process.send_signal(signal.SIGINT)
                time.sleep(0.1)
        code = process.wait(timeout=30)
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
    stderr = process.stderr.read()
    assert code == 143, stderr[-2000:]
    assert "Traceback" not in stderr and "did not finish its tick" in stderr
    last = json.loads(events.read_text().splitlines()[-1])
    assert last["event"] == "stop" and last["stopped_by"] == "SIGTERM: a tick hung, exited without it"
    assert last["sounds"].get("fault", 0) >= 2  # the watchdog's while it hung, and the one at the stop
    assert len(open_walk(tmp_path / "rec")) >= 3  # the recording was closed and reads


def test_a_run_stopped_by_max_ticks_says_so_in_its_words(tmp_path, config, stub, caplog):
    """Found by a README walk-through: the log said "stopped after 20 ticks (max_loop_count)", an internal name."""
    rng = np.random.default_rng(0)
    with WalkWriter(tmp_path / "walk", WalkMeta(fps=3.0, width_px=64, height_px=48), video="png") as writer:
        for i in range(6):
            writer.add(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    assert main(["run", "--config", str(config), "--model", str(stub), "--allow-untrained", "--camera", str(tmp_path / "walk"),
                 "--max-ticks", "2"]) == 0
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert events[-1]["stopped_by"] == "--max-ticks reached" and "stopped after 2 ticks (--max-ticks reached)" in caplog.text
