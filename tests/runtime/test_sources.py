"""Clock-paced sources: frames from files and walks released by the clock, as a camera would give them."""

import numpy as np
import pytest

from walkaid.config import CameraConfig
from walkaid.errors import UserError
from walkaid.runtime.camera import make_source
from walkaid.runtime.clock import VirtualClock
from walkaid.runtime.sources import PacedSource, TimedImage, VideoFileSource, WalkSource

from .fakes import ScriptedModel, make_loop, read_each_tick


def frames(n, fps=3.0):
    return lambda: (TimedImage(i, 10.0 + i / fps, np.full((4, 4, 3), i, np.uint8)) for i in range(n))


def test_paced_source_releases_frames_by_the_clock_and_skips_to_the_newest():
    clock = VirtualClock(50.0)
    source = PacedSource("test", frames(30, fps=15.0), clock)
    source.open()
    first = source.read()
    assert first.index == 0 and first.capture_time_s == 50.0 and first.source_t_s == 10.0
    assert source.read() is None  # nothing new yet
    clock.sleep_until(50.0 + 1 / 3)
    frame = source.read()
    assert frame.index == 5  # frames 1-4 skipped, as a camera would
    assert frame.capture_time_s == pytest.approx(50.0 + 5 / 15)
    clock.sleep_until(60.0)
    assert source.read().index == 29 and source.read() is None and source.finished


def test_walk_source_replays_a_recorded_walk(tmp_path):
    from walkaid.data.walk import WalkMeta
    from walkaid.data.walk_writer import WalkWriter

    with WalkWriter(tmp_path / "walk", WalkMeta(fps=3.0, width_px=16, height_px=8), video="png") as writer:
        for i in range(4):
            writer.add(np.full((8, 16, 3), 40 * i, np.uint8), t_s=i / 3, speed_mps=1.0, yaw_rate_rps=0.0)
    clock = VirtualClock()
    loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=WalkSource(tmp_path / "walk", clock))
    loop.source.open()
    summary = loop.start(3.0)
    assert summary.stopped_by == "source finished"
    got = [r for r in records if r.frame is not None]
    assert [r.frame_index for r in got] == [0, 1, 2, 3]
    assert [int(r.image_bgr[0, 0, 0]) for r in got] == [0, 40, 80, 120]


def test_video_file_source_reads_a_video(tmp_path):
    import cv2

    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 3.0, (32, 16))
    for i in range(3):
        writer.write(np.full((16, 32, 3), 60 * i, np.uint8))
    writer.release()
    clock = VirtualClock()
    source = make_source(CameraConfig(device=str(path)), clock)
    assert isinstance(source, VideoFileSource)
    source.open()
    got = [frame.index for frame in read_each_tick(source, clock, 6)]
    assert got == [0, 1, 2] and source.finished
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video")
    with pytest.raises(UserError):
        make_source(CameraConfig(device=str(bad)), clock).open()
