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
