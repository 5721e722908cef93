"""The live camera: its grabber (drop-out, reconnect with backoff, reopen when the loop finds it
frozen), and make_source picking a camera, a file or a walk from camera.device."""

import pytest

from walkaid.config import CameraConfig
from walkaid.errors import UserError
from walkaid.runtime.camera import CameraSource, make_source
from walkaid.runtime.clock import SystemClock, VirtualClock

from .fakes import CameraRig, ScriptedModel, make_loop, wait_until


def camera(rig, **kwargs):
    settings = dict(fps=200.0, reconnect_min_s=0.01, reconnect_max_s=0.04, open_timeout_s=5.0)
    settings.update(kwargs)
    return CameraSource(0, SystemClock(), opener=rig.opener, **settings)


def test_camera_gives_each_new_frame_once_with_increasing_capture_times():
    rig = CameraRig()
    source = camera(rig)
    source.open()
    try:
        frames = []
        for _ in range(5):
            frame = source.read(timeout_s=2.0)
            assert frame is not None
            frames.append(frame)
        assert [f.index for f in frames] == sorted({f.index for f in frames})
        assert all(a.capture_time_s < b.capture_time_s for a, b in zip(frames, frames[1:]))
    finally:
        source.close()


def test_camera_waits_for_a_frame_captured_after_the_tick():
    rig = CameraRig()
    source = camera(rig)
    source.open()
    try:
        tick_s = SystemClock().now() + 0.05
        frame = source.read(not_before_s=tick_s, timeout_s=2.0)
        assert frame is not None and frame.capture_time_s >= tick_s
    finally:
        source.close()


def test_camera_drop_out_then_reconnect_with_backoff():
    rig = CameraRig()
    source = camera(rig)
    source.open()
    try:
        assert source.read(timeout_s=2.0) is not None
        rig.unplugged = True
        assert wait_until(lambda: source.problem is not None)
        opens_before = rig.opens
        assert wait_until(lambda: rig.opens >= opens_before + 3)  # keeps trying while unplugged
        assert source.read(timeout_s=0.05) is None
        rig.unplugged = False
        assert wait_until(lambda: source.read(timeout_s=0.05) is not None)
        assert source.problem is None and source.reconnects >= 1
    finally:
        source.close()


def test_reconnect_backoff_doubles_up_to_the_maximum():
    rig = CameraRig()
    source = camera(rig, reconnect_min_s=0.01, reconnect_max_s=0.04)
    waits = []
    source._stop.wait = lambda s: waits.append(s) or len(waits) > 6  # record the waits, stop after 7
    rig.unplugged = True
    source._run(source._generation)  # the grabber loop, in this thread
    assert waits[:7] == pytest.approx([0.01, 0.02, 0.04, 0.04, 0.04, 0.04, 0.04])


class JumpingClock:
    """A clock that moves on 1 s at each look: every grab is a second after the one before."""

    def __init__(self):
        self.t_s = 0.0

    def now(self):
        self.t_s += 1.0
        return self.t_s


def test_the_camera_leaves_frozen_frames_to_the_loop():
    """Whether frames are frozen is the loop's one rule (FrozenDetector): the camera hands them on."""
    rig = CameraRig()
    rig.frozen = True
    source = CameraSource(0, JumpingClock(), opener=rig.opener, fps=200.0, reconnect_min_s=0.01, reconnect_max_s=0.04)
    source.open()
    try:
        frames = [source.read(timeout_s=2.0) for _ in range(6)]  # identical, and seconds apart
        assert all(f is not None for f in frames) and not source.lost and source.problem is None
        assert rig.opens == 1
    finally:
        source.close()


def test_reopen_lets_go_of_the_camera_and_is_lost_until_the_reopened_one_gives_a_frame():
    rig = CameraRig()
    captures = []

    def opener(*args):
        captures.append(rig.opener(*args))
        return captures[-1]

    source = CameraSource(0, SystemClock(), opener=opener, fps=200.0, reconnect_min_s=0.01, reconnect_max_s=0.04)
    source.open()
    try:
        assert source.read(timeout_s=2.0) is not None
        source.reopen("frozen: identical frames for 2.0 s")
        assert wait_until(lambda: source.lost and not captures[0].opened)  # let go of; no read asks for a frame: still lost
        assert source.problem == "frozen: identical frames for 2.0 s"
        assert wait_until(lambda: source.read(timeout_s=0.05) is not None)
        assert len(captures) == 2 and source.reconnects == 1 and not source.lost and source.problem is None
    finally:
        source.close()


def test_a_frozen_camera_in_the_loop_gives_the_fault_sound_and_is_reopened():
    rig = CameraRig()
    clock = SystemClock()
    source = CameraSource(0, clock, opener=rig.opener, fps=200.0, reconnect_min_s=0.01, reconnect_max_s=0.04)
    source.open()
    try:
        rig.frozen = True
        opens = rig.opens
        loop, records, _ = make_loop(ScriptedModel([0.9]), clock=clock, source=source, frozen_after_s=0.1,
                                     frame_wait_s=0.05, observers=[lambda r: rig.opens > opens and loop.stop()])
        loop.start(20.0, 400)  # until the camera was reopened (at most 20 s)
        assert rig.opens > opens
        fault = next(r for r in records if r.fault)
        assert fault.sound == "fault" and fault.fault.startswith("camera lost: frozen: identical frames")
        assert loop.summary.faults == 1
    finally:
        source.close()


def test_a_camera_that_cannot_open_is_one_user_error():
    rig = CameraRig()
    rig.unplugged = True
    with pytest.raises(UserError, match="cannot open the camera"):
        camera(rig).open()


def test_a_camera_that_gives_no_frames_is_one_user_error():
    rig = CameraRig()
    source = camera(rig, open_timeout_s=0.2)
    rig_grab = rig.opener

    def opener(*args):
        capture = rig_grab(*args)
        capture.grab = lambda: False
        return capture

    source._open_capture = lambda: opener(0, 1, 1, 1)
    with pytest.raises(UserError, match="no frame"):
        source.open()


def test_make_source_picks_the_kind_from_camera_device(tmp_path):
    clock = VirtualClock()
    assert isinstance(make_source(CameraConfig(device=0), clock), CameraSource)
    assert isinstance(make_source(CameraConfig(device="/dev/null"), clock), CameraSource)
    with pytest.raises(UserError, match="camera /dev/video7: no such device"):
        make_source(CameraConfig(device="/dev/video7"), clock)  # refused as `config check` refuses it
    with pytest.raises(UserError, match="missing.mp4: no such file, folder or device"):
        make_source(CameraConfig(device=str(tmp_path / "missing.mp4")), clock)
    with pytest.raises(UserError, match="an empty folder"):  # neither a walk nor a folder of images
        make_source(CameraConfig(device=str(tmp_path)), clock)
