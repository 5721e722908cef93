"""The annotated replay video: the camera frame, the generated image I', a probability bar,
the state and the warnings, one video frame per loop tick that had a frame.

I' is what the GAN would expect to see if the way ahead were clear; where it differs from
the input, GONet's residual features grow and p falls. Seeing the two side by side is the
quickest way to understand a warning (or a false alarm).
"""

from __future__ import annotations

import logging
import queue
import shutil
import subprocess
import threading
import time
from pathlib import Path
from typing import Mapping

import cv2
import numpy as np

from walkaid.runtime.scheduler import HAZARD_SOUNDS, Sound

log = logging.getLogger(__name__)

PANEL_PX = 256  # height of the frame and I' panels
BAR_PX = 36  # width of the probability bar
TEXT_PX = 44  # height of the text strip below

_WHITE = (255, 255, 255)
_RED = (40, 40, 230)
_GREEN = (60, 190, 60)
_AMBER = (0, 190, 255)
_GREY = (110, 110, 110)
# What the wearer hears, as the frames show it while it plays: text and colour per sound.
SOUND_LABELS = {"hazard": ("WARNING: hazard", _RED), "urgent": ("WARNING: urgent", _RED),
                "fault": ("FAULT: do not rely on it", _AMBER), "ready": ("sound: ready", _GREEN),
                "recovered": ("sound: recovered", _GREEN), "alive": ("sound: alive", _GREY)}


def generated_to_bgr(generated) -> np.ndarray | None:
    """I' as the model returns it (tensor or array (1, C, S, S) in [-1, 1]) -> BGR uint8 (S, S, 3).

    Stereo models give 6 channels: the left view is shown.
    """
    if generated is None:
        return None
    array = generated.detach().cpu().numpy() if hasattr(generated, "detach") else np.asarray(generated)
    rgb = np.moveaxis(array.reshape(array.shape[-3:])[:3], 0, -1)  # (S, S, 3)
    image = np.clip((rgb + 1.0) * 127.5 + 0.5, 0, 255).astype(np.uint8)
    return cv2.cvtColor(image, cv2.COLOR_RGB2BGR)


def _fit_height(image: np.ndarray, height_px: int) -> np.ndarray:
    h, w = image.shape[:2]
    width_px = max(1, int(round(w * height_px / h)))
    return cv2.resize(image, (width_px, height_px), interpolation=cv2.INTER_AREA if h > height_px else cv2.INTER_LINEAR)


def _probability_bar(p: float | None, t_enter: float, t_exit: float) -> np.ndarray:
    bar = np.full((PANEL_PX, BAR_PX, 3), 30, np.uint8)
    for threshold, colour in ((t_enter, _RED), (t_exit, _GREEN)):
        y = int(round((1.0 - threshold) * (PANEL_PX - 1)))
        cv2.line(bar, (0, y), (BAR_PX - 1, y), colour, 1)
    if p is not None and np.isfinite(p):
        top = int(round((1.0 - p) * (PANEL_PX - 1)))
        colour = _GREEN if p >= t_exit else _RED if p < t_enter else _AMBER
        cv2.rectangle(bar, (6, top), (BAR_PX - 7, PANEL_PX - 1), colour, -1)
    return bar


def compose(
    frame_bgr: np.ndarray,
    generated_bgr: np.ndarray | None,
    *,
    t_s: float,
    p: float | None,
    state: str,
    sound: str | None,
    truth: int | None,
    t_enter: float,
    t_exit: float,
) -> np.ndarray:
    """One annotated video frame: [frame | I' | p bar] over a text strip; BGR uint8."""
    left = _fit_height(frame_bgr, PANEL_PX)
    middle = _fit_height(generated_bgr, PANEL_PX) if generated_bgr is not None else np.zeros((PANEL_PX, PANEL_PX, 3), np.uint8)
    cv2.putText(left, "input", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _WHITE, 1, cv2.LINE_AA)
    cv2.putText(middle, "generated I'", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _WHITE, 1, cv2.LINE_AA)
    top = np.concatenate([left, middle, _probability_bar(p, t_enter, t_exit)], axis=1)
    strip = np.full((TEXT_PX, top.shape[1], 3), 20, np.uint8)
    unsafe = state == "UNSAFE"
    p_text = f"p {p:.2f}" if p is not None and np.isfinite(p) else "p --"
    truth_text = {1: "truth: clear", 0: "truth: blocked"}.get(truth, "")
    cv2.putText(strip, f"{t_s:7.1f} s  {p_text}  {state}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                _RED if unsafe else _GREEN, 1, cv2.LINE_AA)
    cv2.putText(strip, truth_text, (6, 38), cv2.FONT_HERSHEY_SIMPLEX, 0.45, _GREY, 1, cv2.LINE_AA)
    if sound in SOUND_LABELS:  # playing during this frame
        text, colour = SOUND_LABELS[sound]
        cv2.putText(strip, text, (top.shape[1] // 2, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 2, cv2.LINE_AA)
        if sound in (*HAZARD_SOUNDS, Sound.FAULT.value):  # a frame around the picture: act now
            cv2.rectangle(top, (0, 0), (top.shape[1] - 1, PANEL_PX - 1), colour, 3)
    return np.concatenate([top, strip], axis=0)


class AnnotatedVideo:
    """Composes and writes annotated frames to an mp4 (OpenCV mp4v) in a helper thread.

    Encoding costs about as much as a small model's inference, so on a two-core laptop it runs
    beside the loop instead of after it. Frames keep their order; the queue is bounded, so a
    slow disk slows the replay instead of filling memory.
    """

    QUEUE_FRAMES = 16

    def __init__(self, path: str | Path, fps: float, t_enter: float, t_exit: float,
                 sound_durations_s: Mapping[str, float] | None = None):
        self.path = Path(path)
        self.fps = fps
        self.t_enter, self.t_exit = t_enter, t_exit
        self.sound_durations_s = {str(getattr(k, "value", k)): v for k, v in (sound_durations_s or {}).items()}
        self.frames = 0
        self.busy_s = 0.0  # time the helper thread spent composing and encoding
        self._writer: cv2.VideoWriter | None = None
        self._playing: tuple[str, float] | None = None  # (sound, when it ends)
        self._queue: queue.Queue = queue.Queue(maxsize=self.QUEUE_FRAMES)
        self._thread = threading.Thread(target=self._run, name="walkaid-replay-video", daemon=True)
        self._thread.start()

    def submit(self, frame_bgr: np.ndarray, generated, *, t_s: float, p: float | None, state: str,
               sound: str | None, truth: int | None) -> None:
        """Queue one tick's frame; ``sound`` is the sound started this tick, if any. The frame shows the
        sound playing during it: the one it starts, or one started earlier that has not ended (a sound
        of unknown length shows on its first frame only)."""
        if sound:
            self._playing = (str(sound), t_s + self.sound_durations_s.get(sound, 0.0))
        playing = self._playing[0] if self._playing and (sound or t_s < self._playing[1] - 1e-6) else None
        self._queue.put((frame_bgr, generated, dict(t_s=t_s, p=p, state=state, sound=playing, truth=truth)))

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            started = time.perf_counter()
            frame_bgr, generated, labels = item
            try:
                self._write(compose(frame_bgr, generated_to_bgr(generated), t_enter=self.t_enter, t_exit=self.t_exit, **labels))
            except Exception:  # the video is a by-product: the replay goes on without it
                log.exception("annotated video frame failed")
            self.busy_s += time.perf_counter() - started

    def _write(self, image_bgr: np.ndarray) -> None:
        if self._writer is None:
            h, w = image_bgr.shape[:2]
            self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self._writer.isOpened():
                log.error("%s: OpenCV cannot write mp4 here; no annotated video", self.path)
        if self._writer.isOpened():
            self._writer.write(np.ascontiguousarray(image_bgr))
            self.frames += 1

    def close(self) -> None:
        """Write what is queued and finish the file."""
        self._queue.put(None)
        self._thread.join()
        if self._writer is not None:
            self._writer.release()


def mux_audio(video_path: Path, audio_path: Path) -> Path | None:
    """With ffmpeg installed, a copy of the video with the warning audio track; None otherwise."""
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None or not video_path.exists() or not audio_path.exists():
        return None
    out = video_path.with_name(video_path.stem + "-audio.mp4")
    command = [ffmpeg, "-y", "-loglevel", "error", "-i", str(video_path), "-i", str(audio_path),
               "-c:v", "copy", "-c:a", "aac", str(out)]
    try:
        subprocess.run(command, check=True, capture_output=True, timeout=300)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as exc:
        log.warning("ffmpeg could not add the audio to %s: %s", video_path, exc)
        return None
    out.replace(video_path)
    return video_path
