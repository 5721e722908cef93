"""Replay: a recorded walk (or a video, or a folder of images) through the live loop, into a report.

Replay builds the loop exactly as ``walkaid run`` does (:func:`walkaid.runtime.loop.build_loop_parts`
and :class:`walkaid.runtime.loop.Loop`); only two parts differ:

- the **source** is a clock-paced file source (:mod:`walkaid.replay.inputs`) instead of the camera;
- the **clock** is a :class:`~walkaid.runtime.clock.VirtualClock` started at the walk's first
  frame time, which jumps straight to each tick, so the loop runs as fast as the CPU allows and
  every time it records is walk time (``--realtime`` uses the system clock and paces like live).

The audio sink is the recording backend, so ``audio.wav`` is what the wearer would have
heard, sample-aligned with the walk. Two observers write as the ticks happen (``EventLogger`` the
event log, ``ReplayRecorder`` the timeline and the annotated video), so a replay stopped by bad input keeps everything up
to that point; ``summary.json`` then says ``"partial": true`` and why.

Deterministic outputs: ``timeline.csv`` and ``events.jsonl`` hold walk time only (the timeline's
numbers at fixed precision, the event log's unrounded and without its stage timings), so the same
input, config and model give byte-identical files. Machine-dependent numbers (x real time, ms per stage) go to
``timings.json`` and the ``speed`` block of ``summary.json``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walkaid import __version__
from walkaid.errors import Interrupted, UserError
from walkaid.jsonsafe import json_safe
from walkaid.outdir import atomic_write_text, check_writable_dir, require_empty_dir
from walkaid.replay.inputs import ReplayInput, open_input
from walkaid.replay.recorded import recorded_p
from walkaid.runtime.loop import TickRecord
from walkaid.runtime.scheduler import HAZARD_SOUNDS
from walkaid.runtime.signals import Signals, describe

log = logging.getLogger(__name__)

SUMMARY_FORMAT = "walkaid-replay/1"
TIMELINE_COLUMNS = ("t_s", "frame", "p", "state", "truth", "sound", "fault",
                    "energy_left", "energy_centre", "energy_right")
OUTPUTS = ("timeline.csv", "events.jsonl", "audio.wav", "annotated.mp4", "report.html", "timeline.png", "thumbs",
           "summary.json", "timings.json")
THUMB_PATTERN = "tick-*.jpg"  # report.py's thumbs/tick-NNNNNN.jpg: --force removes these, never other files there
# Show a progress bar from this many ticks on (about a minute of walk at 3 Hz).
PROGRESS_MIN_TICKS = 200


def check_out_dir(out_dir: str | Path, force: bool = False) -> Path:
    """``out_dir`` as a Path; one that exists and is not empty is refused unless ``force``
    (which then replaces only the files replay writes: :func:`remove_earlier_outputs`)."""
    from walkaid.data.walk import META_FILE as WALK_META_FILE

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    if (out / WALK_META_FILE).is_file():  # --force would write the report among a walk's own files
        raise UserError(f"--out {out}: a recorded walk ({WALK_META_FILE}); give the report a folder of its own")
    if not force:
        require_empty_dir(out, "use --force to replace its replay files", flag="--out")
    return check_writable_dir(out)


def check_out_apart(out_dir: str | Path, input_path: str | Path) -> None:
    """Refuse an ``--out`` whose results would land among the input's frames (the input folder or one inside it),
    or whose ``--force`` would remove the input (an earlier replay's ``annotated.mp4`` or ``thumbs/`` replayed again)."""
    out, source = Path(out_dir).resolve(), Path(input_path).resolve()
    if source.is_dir() and out.is_relative_to(source):
        where = "is the input itself" if out == source else f"lies inside the input {input_path}"
        raise UserError(f"--out {out_dir}: {where}; give a folder of its own for the results")
    if source.is_relative_to(out) and source != out and source.relative_to(out).parts[0] in OUTPUTS:
        raise UserError(f"--out {out_dir}: holds the input {input_path} among the files replay writes there (its "
                        f"{source.relative_to(out).parts[0]}); give another folder for the results")


def remove_earlier_outputs(out: Path) -> None:
    """``--force``: remove what an earlier replay wrote (the event log would be appended to),
    and nothing else: in ``thumbs/`` only walkaid's thumbnails, the folder only if then empty."""
    for name in OUTPUTS:
        stale = out / name
        if name == "thumbs" and stale.is_dir():
            for thumb in stale.glob(THUMB_PATTERN):
                thumb.unlink()
            if any(stale.iterdir()):
                log.warning("--force: %s holds files walkaid did not write: left as they are", stale)
            else:
                stale.rmdir()
        elif stale.is_file() or stale.is_symlink():
            stale.unlink()


def _say_what_replay_writes_instead(config, out: Path) -> None:
    """The config's recording and event log are `walkaid run`'s: replay writes its own into --out (found by a
    tester who looked for them where the config said). The default event log is not mentioned."""
    from walkaid.config import EVENT_LOG_AUTO

    if config.audio.backend == "recording" and config.audio.recording_path:
        log.info("audio.recording_path %s is for `walkaid run`: replay writes what the wearer would hear to %s",
                 config.audio.recording_path, out / "audio.wav")
    if config.logging.event_log and config.logging.event_log != EVENT_LOG_AUTO:  # a path the caregiver named
        log.info("logging.event_log %s is for `walkaid run`: replay writes its event log to %s", config.logging.event_log,
                 out / "events.jsonl")


def _fmt(value: float | None, digits: int) -> str:
    if value is None or not math.isfinite(value):
        return ""
    return f"{value:.{digits}f}"


@dataclass
class Timeline:
    """The per-tick record replay keeps in memory (a few numbers per tick; no images)."""

    t_s: list[float] = field(default_factory=list)
    frame: list[int] = field(default_factory=list)
    source_t_s: list[float] = field(default_factory=list)  # the frame's time in the walk (NaN: no frame)
    p: list[float] = field(default_factory=list)
    recorded_p: list[float] = field(default_factory=list)  # as a trace keeps it (recorded.recorded_p): held frames marked
    unsafe: list[bool] = field(default_factory=list)
    sound: list[str] = field(default_factory=list)
    truth: list[int] = field(default_factory=list)  # 1 / 0, -1 unknown
    fault: list[str] = field(default_factory=list)  # the fault in force ("" none), as the wearer is told of it

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "t_s": np.asarray(self.t_s, np.float64), "frame": np.asarray(self.frame, np.int64),
            "source_t_s": np.asarray(self.source_t_s, np.float64),
            "p": np.asarray(self.p, np.float64), "unsafe": np.asarray(self.unsafe, bool),
            "sound": np.asarray(self.sound, dtype=object), "truth": np.asarray(self.truth, np.int64),
            "hazard_sound": np.isin(np.asarray(self.sound, dtype=object), HAZARD_SOUNDS),
            "fault": np.asarray(self.fault, dtype=object),
        }


class ReplayRecorder:
    """The loop observer: one timeline row and one annotated video frame per tick."""

    def __init__(self, out: Path, *, walk_start_s: float, truth_by_frame: dict[int, int],
                 thresholds: dict[str, float], video_fps: float | None, progress=None,
                 sound_durations_s: dict | None = None):
        self.walk_start_s = walk_start_s
        self.walk_offset_s: float | None = None  # walk time = clock time + offset (0 with the virtual clock)
        self.truth_by_frame = truth_by_frame
        self.timeline = Timeline()
        self.stage_s: dict[str, float] = {}
        self.progress = progress
        self._csv_file = open(out / "timeline.csv", "w", newline="")
        self._csv = csv.writer(self._csv_file, lineterminator="\n")
        self._csv.writerow(TIMELINE_COLUMNS)
        self.video = None
        if video_fps:
            from walkaid.replay.video import AnnotatedVideo

            self.video = AnnotatedVideo(out / "annotated.mp4", video_fps, thresholds["t_enter"], thresholds["t_exit"],
                                        sound_durations_s)

    def __call__(self, record: TickRecord) -> None:
        if self.walk_offset_s is None:  # the first tick is the walk's first frame
            self.walk_offset_s = self.walk_start_s - record.scheduled_s
        t_s = record.t_s + self.walk_offset_s
        frame = -1 if record.frame_index is None else record.frame_index
        truth = self.truth_by_frame.get(frame, -1)
        p = math.nan if record.p is None else float(record.p)
        energies = record.energies or (None, None, None)
        self._csv.writerow([
            _fmt(t_s, 3), "" if frame < 0 else frame, _fmt(p, 6), record.state, "" if truth < 0 else truth,
            record.sound or "", record.fault or "", *(_fmt(e, 6) for e in energies),
        ])
        self._csv_file.flush()
        tl = self.timeline
        tl.t_s.append(t_s)
        tl.frame.append(frame)
        tl.source_t_s.append(math.nan if record.source_t_s is None else float(record.source_t_s))
        tl.p.append(p)
        tl.recorded_p.append(recorded_p(record))
        tl.unsafe.append(record.state == "UNSAFE")
        tl.sound.append(record.sound or "")
        tl.truth.append(truth)
        tl.fault.append(record.fault or "")
        for stage, seconds in record.timings_s.items():
            self.stage_s[stage] = self.stage_s.get(stage, 0.0) + seconds
        if self.video is not None and record.image_bgr is not None:
            self.video.submit(record.image_bgr, record.generated, t_s=t_s, p=p, state=record.state,
                              sound=record.sound or None,
                              truth=None if truth < 0 else truth)
        if self.progress is not None:
            self.progress.update(1)

    def close(self) -> None:
        self._csv_file.close()
        if self.video is not None:
            self.video.close()
        if self.progress is not None:
            self.progress.close()


def _truth_by_frame(replay_input: ReplayInput) -> dict[int, int]:
    truth = replay_input.truth
    if truth is not None:
        return {int(f): int(v) for f, v in zip(truth["frame"], truth["traversable"])}
    return replay_input.hand_labels()


def walk_config(config, replay_input: ReplayInput):
    """The config with the fisheye settings of the walk's own camera (:func:`walkaid.data.fisheye.config_for_walk`)."""
    from walkaid.data.fisheye import config_for_walk

    walk = replay_input.walk
    return config if walk is None else config_for_walk(config, walk.meta, str(replay_input.path))


def _decode_first_frame(replay_input: ReplayInput) -> None:
    """Decode the input's first frame: a damaged one is a UserError before anything is written or cleared."""
    next(iter(replay_input.frames()), None)


def run_replay(
    input_path: str | Path,
    out_dir: str | Path,
    config,
    *,
    model=None,
    model_path: str | None = None,
    realtime: bool = False,
    force: bool = False,
    video: bool = True,
    report: bool = True,
    progress: bool = True,
    fps: float | None = None,
) -> dict[str, Any]:
    """Replay ``input_path`` into ``out_dir``; returns the summary (also written as summary.json).

    ``model`` (a loaded model) is used as is, else ``model_path`` or ``config.model.path`` is
    loaded. Bad input raises :class:`UserError` after the summary (``partial: true``) is written,
    unless it was found before anything was written.
    """
    from walkaid.runtime.audio import RecordingSink
    from walkaid.runtime.clock import SystemClock, VirtualClock
    from walkaid.runtime.events import EventLog, EventLogger
    from walkaid.runtime.loop import Loop, build_loop_parts
    from walkaid.runtime.model import load_model

    # walkaid.runtime.signals: a signal abandons start-up at once (the model load excepted) and,
    # once the loop runs, stops it after its tick; the outputs are then finished.
    partial_reason: str | None = None
    failure: BaseException | None = None
    with Signals() as signals:
        check_out_apart(out_dir, input_path)
        out = check_out_dir(out_dir, force)  # --out, input and model are checked before anything is written
        replay_input = open_input(input_path, fps)
        config = walk_config(config, replay_input)
        load_started = time.perf_counter()
        if model is None:
            with signals.deferred():  # importing torch must not be interrupted half-way
                model = load_model(model_path or config.model.path, threads=config.model.threads)
        load_s = time.perf_counter() - load_started
        replay_input.check_model(model, config.fisheye.lens)
        _decode_first_frame(replay_input)  # a damaged first file: refused before --out is cleared
        out.mkdir(parents=True, exist_ok=True)
        remove_earlier_outputs(out)
        _say_what_replay_writes_instead(config, out)
        clock = SystemClock(start_s=replay_input.first_t_s) if realtime else VirtualClock(start_s=replay_input.first_t_s)
        origin_s = clock.now()
        sink = RecordingSink(out / "audio.wav", config.audio.sample_rate_hz, origin_s=origin_s)
        def view_warning(words: str | None, fault: bool) -> None:  # said during the loop, once events.jsonl is open
            event_log.write({"event": "camera_view", "t_s": clock.now(), "warning": words, "fault": fault})

        parts = build_loop_parts(config, model=model, sink=sink, clock=clock, on_view_warning=view_warning)
        thresholds = dataclasses.asdict(parts["hysteresis"].settings)
        rate_hz = config.rate.inference_hz
        expected_ticks = int(math.ceil(replay_input.duration_s * rate_hz))
        bar = None
        if progress and expected_ticks >= PROGRESS_MIN_TICKS:
            from tqdm import tqdm

            bar = tqdm(total=expected_ticks, unit="tick", desc=f"replay {replay_input.path.name}", leave=False, disable=None)
        recorder = ReplayRecorder(
            out, walk_start_s=replay_input.first_t_s,
            truth_by_frame=_truth_by_frame(replay_input), thresholds=thresholds,
            video_fps=rate_hz if video else None, progress=bar, sound_durations_s=parts["sounds"].durations_s,
        )
        # The live aid's event log, without what differs run to run (stage timings, wall-clock time); whole, never
        # rotated (logging.max_bytes bounds the live aid's shared log, not one walk's record).
        event_log = EventLog(out / "events.jsonl", max_bytes=None)
        source = replay_input.make_source(clock)
        observers = [EventLogger(event_log, timings=False, wall_clock=False), recorder]
        loop = Loop(source=source, clock=clock, observers=observers, keep_generated=video, **parts)
        event_log.write({"event": "start", "t_s": clock.now(), "source": source.name, "model": summary_model_name(parts),
                         "audio": sink.name, "hysteresis": thresholds})
        started = time.perf_counter()
        try:
            source.open()
            signals.loop = loop
            if signals.received is None:
                loop.start(rate_hz)
            if signals.received is not None:  # the loop stopped after the tick the signal came in
                loop.summary.stopped_by = signal.Signals(signals.received).name
                raise Interrupted(signals.received)
        except UserError as exc:
            partial_reason, failure = str(exc), exc
        except KeyboardInterrupt as exc:  # a signal (errors.Interrupted) or a plain KeyboardInterrupt: the same partial outputs
            signals.heard()
            partial_reason, failure = f"interrupted ({describe(getattr(exc, 'signum', None))})", exc
        except Exception as exc:  # a bug: keep what was written, say so, then let it surface
            partial_reason, failure = f"replay failed: {type(exc).__name__}: {exc}", exc
        finally:
            source.close()
            getattr(parts["preprocess"], "judge_what_came", lambda: None)()  # a walk of under 5 frames: judged now
            recorder.close()  # waits for the video's last frames: part of the replay's time
            loop_s = time.perf_counter() - started
            timeline = recorder.timeline
            end_s = (timeline.t_s[-1] + 1.0 / rate_hz) if timeline.t_s else replay_input.first_t_s
            sink.close(end_s - (recorder.walk_offset_s or 0.0))
            done = loop.summary
            if failure is None and (nothing := done.nothing_inferred()):  # nothing to score: not a quiet walk
                partial_reason, failure = nothing, UserError(nothing)
            event_log.write({"event": "stop", "t_s": clock.now(), "ticks": len(timeline.t_s), "sounds": dict(sorted(done.sounds.items())),
                             "model_errors": done.model_errors, "stopped_by": done.stopped_by, "partial": partial_reason})
            event_log.close()

        summary = _summary(replay_input, config, parts, thresholds, timeline, partial_reason, out)
        summary["speed"] = _speed(recorder, len(timeline.t_s) / rate_hz, loop_s, load_s, realtime)
        _finish_outputs(out, summary, timeline, replay_input, video=video, report=report)
    if failure is None and signals.received is not None:  # came while the outputs were finished: they are whole
        failure = Interrupted(signals.received)
    if failure is not None:
        raise failure
    return summary


def _speed(recorder: ReplayRecorder, walk_s: float, loop_s: float, load_s: float, realtime: bool) -> dict[str, Any]:
    """How fast the replay ran: times real time, and each stage's milliseconds per tick (timings.json)."""
    ticks = max(1, len(recorder.timeline.t_s))
    video_s = recorder.video.busy_s if recorder.video else 0.0
    return {
        "x_realtime": walk_s / loop_s if loop_s > 0 else None,
        "walk_s": walk_s, "wall_s": loop_s, "model_load_s": load_s, "realtime": realtime,
        "ms_per_tick": {stage: 1000 * s / ticks for stage, s in sorted(recorder.stage_s.items())}
        | {"video (beside the loop)": 1000 * video_s / ticks},
    }


def _finish_outputs(out: Path, summary: dict[str, Any], timeline: Timeline, replay_input: ReplayInput, *,
                    video: bool, report: bool) -> None:
    """After the loop: the sound into the video, the report, timings.json, and summary.json last (its
    ``outputs`` lists what is there)."""
    if video:
        from walkaid.replay.video import mux_audio

        summary["audio_in_video"] = mux_audio(out / "annotated.mp4", out / "audio.wav") is not None
    if report and timeline.t_s:
        from walkaid.replay.report import write_report

        write_report(out, summary, timeline.arrays(), replay_input.truth)
    _write_json(out / "timings.json", summary["speed"])
    # not a file still being written (outdir.atomic_file names it .NAME.XXXXXXXX.tmp)
    # and only replay's own (--force leaves a person's files in --out as they are)
    summary["outputs"] = sorted(p.name for p in out.iterdir() if p.name in OUTPUTS and p.name != "summary.json") + ["summary.json"]
    _write_json(out / "summary.json", summary)


def _summary(replay_input: ReplayInput, config, parts, thresholds, timeline: Timeline,
             partial_reason: str | None, out: Path) -> dict[str, Any]:
    from walkaid.replay.metrics import definitions_for, evaluate
    from walkaid.replay.recorded import Trace, recorded_parts, reference_rows
    from walkaid.runtime.hysteresis import HysteresisSettings

    arrays = timeline.arrays()
    summary: dict[str, Any] = {
        "format": SUMMARY_FORMAT,
        "walkaid_version": __version__,
        "input": str(replay_input.path),
        "kind": replay_input.kind,
        "model": summary_model_name(parts),
        "hysteresis": dict(thresholds),
        "inference_hz": config.rate.inference_hz,
        "frames_in_input": replay_input.frame_count,
        "ticks": len(timeline.t_s),
        "frames_replayed": int(np.unique(arrays["frame"][arrays["frame"] >= 0]).size),
        "partial": partial_reason is not None,
        "reason": partial_reason,
        "sounds": {s: int(np.sum(arrays["sound"] == s)) for s in sorted(set(timeline.sound) - {""})},
        "metrics": None,
        "truth_source": None if replay_input.walk is None else replay_input.walk.truth_source,
    }
    truth = replay_input.truth
    if truth is not None and len(timeline.t_s):
        last_frame = int(arrays["frame"].max())
        seen = truth[truth["frame"] <= last_frame]  # a partial replay is scored on what it saw
        summary["metrics"] = evaluate(t_s=arrays["t_s"], frame=arrays["frame"], p=arrays["p"], unsafe=arrays["unsafe"], truth=seen,
                                      definitions=definitions_for(thresholds["dwell_exit_s"], config.rate.inference_hz))
        # the ceiling and the floors through the same loop, at the frames and times the model's loop saw
        had = arrays["frame"] >= 0
        trace = Trace(str(replay_input.path), arrays["frame"][had], arrays["source_t_s"][had],
                      np.asarray(timeline.recorded_p, np.float64)[had], seen, replay_input.first_t_s)
        references = reference_rows(trace, config, HysteresisSettings(**thresholds), recorded_parts(config))
        summary["references"] = {name: {key: m[key] for key in REFERENCE_KEYS} | {"per_frame": {
            "balanced_accuracy": m["per_frame"]["balanced_accuracy"]}}
            for name, m in references.items()}
    elif any(v >= 0 for v in timeline.truth):
        summary["metrics"], summary["references"] = hand_label_scores(arrays["p"], arrays["truth"])
    return summary


def hand_label_scores(p: np.ndarray, labels: np.ndarray) -> tuple[dict, dict]:
    """The model's per-frame scores against hand labels (1 traversable, 0 blocked, -1 none per tick), and beside
    them, on the same frames, the labels themselves and both constant answers. A labelled tick without a p (a
    fault, a model error) is left out of every row alike, and counted."""
    from walkaid.replay.metrics import frame_scores

    p, labels = np.asarray(p, np.float64), np.asarray(labels)
    known = labels >= 0
    scored = known & np.isfinite(p)
    p, labels = p[scored], labels[scored]
    metrics = {"per_frame": frame_scores(p, labels), "labelled_without_p": int(known.sum() - scored.sum())}
    references = {name: {"per_frame": frame_scores(ref_p, labels)} for name, ref_p in (
        ("oracle", labels.astype(float)), ("always_unsafe", np.zeros(len(p))), ("never_unsafe", np.ones(len(p))))}
    return metrics, references


# What summary.json keeps of each reference policy's metrics (the figures the report and console show).
REFERENCE_KEYS = ("hazards_scored", "hazards_warned", "walls_scored", "walls_warned", "lead_s_median", "lead_s_min",
                  "clear_walking_min", "false_alarms", "false_alarms_per_10min", "clear_time_unsafe_fraction",
                  "per_type", "per_distance", "missed_because")


def summary_model_name(parts: dict[str, Any]) -> str | None:
    return getattr(parts["model"], "path", None)


def _write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(json_safe(data), indent=2) + "\n")
