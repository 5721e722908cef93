"""How many CPU threads the work takes.

torch and OpenCV each start a thread per core unless told otherwise: on the wearer's two-core
laptop, or beside a training run given one core, that takes the core meant to stay free.
"""


import os

_video_threads: int | None = None  # FFmpeg's decoding threads per video: use_threads sets it; None = FFmpeg's choice


def use_threads(threads: int) -> None:
    """Run torch and OpenCV on ``threads`` threads each (1: one core; OpenCV at most one per core),
    and decode the videos :func:`open_video` opens on as many."""
    global _video_threads
    import cv2
    import torch

    torch.set_num_threads(threads)
    _video_threads = min(threads, os.cpu_count() or 1)
    cv2.setNumThreads(_video_threads)


def open_video(path):
    """``cv2.VideoCapture`` of a video file, its decoder held to the threads :func:`use_threads` gave (FFmpeg
    starts one per core otherwise, which cv2.setNumThreads does not reach), where its backend takes that.
    ``walkaid adapt`` sets no threads: an offline job, it decodes and trains on every core."""
    import cv2

    if _video_threads is not None:
        capture = cv2.VideoCapture(str(path), cv2.CAP_ANY, [cv2.CAP_PROP_N_THREADS, _video_threads])
        if capture.isOpened():
            return capture
        capture.release()  # a backend that takes no thread count (an OpenCV built without FFmpeg) refuses to open
    return cv2.VideoCapture(str(path))
