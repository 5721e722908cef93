"""How many CPU threads the work takes.

torch and OpenCV each start a thread per core unless told otherwise: on the wearer's two-core
laptop, or beside a training run given one core, that takes the core meant to stay free.
"""


import os


def use_threads(threads: int) -> None:
    """Run torch and OpenCV on ``threads`` threads each (1: one core; OpenCV at most one per core).
    A video's decoding (FFmpeg's own threads) is not held to it."""
    import cv2
    import torch

    torch.set_num_threads(threads)
    cv2.setNumThreads(min(threads, os.cpu_count() or 1))
