"""walkaid.threads: torch and OpenCV held to the threads asked for."""

import os
import subprocess
import sys


def test_loading_a_model_holds_torch_and_opencv_to_its_threads(tiny_model):
    """Found by an audit: config model.threads pinned torch only; OpenCV's remap took a thread per core."""
    code = ("import cv2, torch, sys; from walkaid.runtime.model import load_model; cv2.setNumThreads(2); torch.set_num_threads(2); "
            f"load_model({str(tiny_model)!r}, threads=1); print(torch.get_num_threads(), cv2.getNumThreads())")
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENCV_FOR_THREADS_NUM")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout.split()
    assert out == ["1", "1"]


def test_a_videos_decoder_is_held_to_the_threads_too(tmp_path):
    """Found in session 37's notes: FFmpeg started a decoding thread per core for every video replayed or tuned,
    which cv2.setNumThreads does not reach: the core left free for the wearer's loop was taken."""
    import cv2
    import numpy as np

    video = tmp_path / "v.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10, (320, 160))
    for i in range(5):
        writer.write(np.full((160, 320, 3), 40 * i, np.uint8))
    writer.release()
    code = ("import sys, cv2; from walkaid.threads import open_video, use_threads; use_threads(1); "
            "capture = open_video(sys.argv[1]); ok, frame = capture.read(); "
            "print(ok, frame.shape, int(capture.get(cv2.CAP_PROP_N_THREADS)))")
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENCV_FOR_THREADS_NUM")}
    done = subprocess.run([sys.executable, "-c", code, str(video)], capture_output=True, text=True, check=True, env=env)
    assert done.stdout.split() == ["True", "(160,", "320,", "3)", "1"]  # decoded, on one thread


def test_a_video_backend_that_takes_no_thread_count_still_opens_the_video(monkeypatch):
    """Found by a review: a backend other than FFmpeg (an OpenCV built without it) refuses to open a video given
    parameters it does not know, so every video would have been refused there."""
    import cv2

    from walkaid import threads

    opened = []

    class NoThreadCount:
        def __init__(self, path, *api_and_params):
            self.ok = not api_and_params
            opened.append(api_and_params)

        def isOpened(self):
            return self.ok

        def release(self):
            pass

    monkeypatch.setattr(cv2, "VideoCapture", NoThreadCount)
    monkeypatch.setattr(threads, "_video_threads", 1)
    assert threads.open_video("walk.mp4").isOpened() and opened == [(cv2.CAP_ANY, [cv2.CAP_PROP_N_THREADS, 1]), ()]
