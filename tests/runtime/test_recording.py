"""walkaid run --record: a readable walk, never delaying the loop, surviving a full disk."""

import csv

import numpy as np
import pytest

from walkaid.data.walk import open_walk, read_meta
from walkaid.runtime import recording
from walkaid.runtime.recording import SOUNDS_FILE, WalkRecorder

from .fakes import ScriptedModel, ScriptedSource, make_loop, stall


def image_source(clock):
    """A smooth gradient plus a little noise: a fair test for JPEG as well as PNG."""
    source = ScriptedSource(clock)
    y, x = np.mgrid[0:48, 0:64]
    noise = np.random.default_rng(0).integers(0, 8, (48, 64, 3))
    source.image = (np.stack([x * 3, y * 4, (x + y) * 2], axis=-1) + noise).clip(0, 255).astype(np.uint8)
    return source


@pytest.mark.parametrize("image_format", ["png", "jpg"])
def test_recording_is_a_readable_walk_with_model_labels_and_sounds(tmp_path, image_format):
    recorder = WalkRecorder(tmp_path / "rec", fps=3.0, image_format=image_format)
    loop, records, clock = make_loop(ScriptedModel([0.9, 0.9, 0.1, 0.1, 0.9]), observers=[recorder])
    loop.source = image_source(clock)
    loop.start(3.0, 5)
    recorder.close()
    walk = open_walk(tmp_path / "rec")
    assert len(walk) == 5 and recorder.dropped_frames == 0
    assert list(walk.telemetry["t_s"]) == [r.capture_time_s - records[0].capture_time_s for r in records]
    assert list(walk.labels["source"]) == ["model"] * 5
    assert list(walk.labels["probability"]) == [0.9, 0.9, 0.1, 0.1, 0.9]
    assert list(walk.labels["label"]) == [1, 1, 0, 0, 1]
    with open(tmp_path / "rec" / SOUNDS_FILE) as f:
        rows = list(csv.DictReader(f))
    assert [r["sound"] for r in rows] == ["ready", "", "hazard", "", ""]
    assert [r["state"] for r in rows] == ["SAFE", "SAFE", "UNSAFE", "UNSAFE", "SAFE"]  # zero dwell
    frame = next(walk.frames())
    if image_format == "png":  # lossless
        assert np.array_equal(frame.image_bgr, records[0].frame.image_bgr)
    else:  # JPEG: lossy but close
        error = np.abs(frame.image_bgr.astype(int) - records[0].frame.image_bgr).mean()
        assert error < 4


def test_a_recording_under_the_default_circle_records_the_circle_its_frames_were_read_through(tmp_path):
    from walkaid.config import FisheyeConfig

    recorder = WalkRecorder(tmp_path / "rec", fps=3.0, fisheye_config=FisheyeConfig())
    loop, _, clock = make_loop(ScriptedModel([0.9, 0.9]), observers=[recorder])
    loop.source = image_source(clock)  # 64 x 48 frames
    loop.start(3.0, 2)
    recorder.close()
    camera = read_meta(tmp_path / "rec").camera
    assert (camera.cx_px, camera.cy_px, camera.radius_px) == (31.5, 23.5, 24.0)


def test_a_crash_leaves_a_readable_prefix(tmp_path, monkeypatch):
    """The writer thread ends without closing a file (as in a crash): what it wrote is readable all the same."""
    finish = WalkRecorder._finish
    monkeypatch.setattr(WalkRecorder, "_finish", lambda self: None)  # no WalkWriter.close, no file closed
    recorder = WalkRecorder(tmp_path / "rec", fps=3.0)
    loop, _, clock = make_loop(ScriptedModel([0.9]), observers=[recorder])
    loop.source = image_source(clock)
    loop.start(3.0, 4)
    recorder._queue.put(recording._STOP)
    recorder._thread.join(5)
    assert not recorder._thread.is_alive() and recorder.recorded_frames == 4
    try:
        assert read_meta(tmp_path / "rec").frames is None  # unfinished: no frame count
        walk = open_walk(tmp_path / "rec", allow_incomplete=True)  # the files are still open
        assert len(walk) == 4 and len(list(walk.frames())) == 4
        assert len(walk.labels) == 4
    finally:
        finish(recorder)  # close the files the "crash" left open


def test_a_slow_disk_drops_frames_and_never_blocks_the_loop(tmp_path, monkeypatch):
    gate = stall(monkeypatch, WalkRecorder, "_write")
    recorder = WalkRecorder(tmp_path / "rec", fps=3.0, queue_frames=2)
    loop, records, clock = make_loop(ScriptedModel([0.9]), observers=[recorder])
    loop.source = image_source(clock)
    loop.start(3.0, 10)  # returns although the writer is stuck
    assert len(records) == 10
    gate.set()
    recorder.close()
    assert recorder.dropped_frames >= 10 - 2 - 1  # queue of 2, one in the writer's hands
    assert recorder.recorded_frames + recorder.dropped_frames == 10
    assert len(open_walk(tmp_path / "rec")) == recorder.recorded_frames


@pytest.mark.parametrize("error, reason", [
    (OSError(28, "No space left on device"), "No space left on device"),
    # found by a helper: any other exception (an encoder's cv2.error, a bug) killed the writer thread with
    # no reason, and the loop then said the disk was too slow
    (RuntimeError("encoder fell over"), "RuntimeError: encoder fell over"),
])
def test_a_write_that_fails_stops_the_recording_with_its_reason_not_the_warnings(tmp_path, monkeypatch, caplog, error, reason):
    calls = []
    original = WalkRecorder._write

    def fails_after_two(self, record):
        calls.append(record.index)
        if len(calls) > 2:
            raise error
        original(self, record)

    monkeypatch.setattr(WalkRecorder, "_write", fails_after_two)
    recorder = WalkRecorder(tmp_path / "rec", fps=3.0)
    loop, records, clock = make_loop(ScriptedModel([0.9, 0.9, 0.9, 0.1, 0.1]), observers=[recorder])
    loop.source = image_source(clock)
    loop.start(3.0, 5)
    recorder.close()
    assert [r.sound for r in records][:4] == ["ready", None, None, "hazard"]
    assert recorder.stopped_reason == reason
    assert "recording" in caplog.text and "stopped" in caplog.text
    assert len(open_walk(tmp_path / "rec")) == 2


def test_refuses_to_record_over_an_existing_walk(tmp_path):
    import pytest

    from walkaid.errors import UserError

    (tmp_path / "rec").mkdir()
    (tmp_path / "rec" / "keep.txt").write_text("x")
    with pytest.raises(UserError, match="not empty"):
        WalkRecorder(tmp_path / "rec", fps=3.0)


def test_storage_that_stalls_at_the_stop_is_said_and_counted(tmp_path, monkeypatch, caplog):
    """Found by a fault-injection audit: with the writer stalled at the stop the log said "0 dropped" and the
    queued frames vanished, leaving an unfinished walk without a word."""
    gate = stall(monkeypatch, WalkRecorder, "_write")
    recorder = WalkRecorder(tmp_path / "rec", fps=3.0, queue_frames=8)
    loop, records, clock = make_loop(ScriptedModel([0.9]), observers=[recorder])
    loop.source = image_source(clock)
    loop.start(3.0, 6)
    recorder.close(timeout_s=0.5)
    try:
        assert recorder.dropped_frames == 5  # one in the writer's hands, five queued
        said = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
        assert any("5 queued frame(s) lost" in m and "unfinished" in m for m in said), said
    finally:
        gate.set()
