"""The application's one YAML config, validated into typed, strict objects.

Every field has a default, bounds and a description naming its unit and, where it matters,
which direction makes the aid *more sensitive* (more warnings, fewer missed hazards, more
false alarms). Unknown keys are errors: a typo must never silently fall back to a default.

``load_config(path)`` returns a :class:`WalkaidConfig` or raises :class:`ConfigError`, whose
``problems`` are one line each: ``file:line: key.path: bad value -> what is allowed``.

The file is read defensively, as it may come from anywhere (:mod:`walkaid.configbase`, the
framework the training config shares): at most :data:`MAX_CONFIG_BYTES`, no YAML aliases (an
alias bomb expands exponentially), no duplicate keys (a second section would silently replace
the first), and every number finite.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Literal

from pydantic import Field

from walkaid.configbase import (MAX_CONFIG_BYTES, Checked, ConfigError, Problem, Section, check, commented_yaml, read_config_file,
                                read_yaml, refuse_another_kind, replaced_value_problems)

# Below this master volume the fault sound may go unheard, so the config is refused.
MIN_VOLUME = 0.2
MAX_BLOCK_S = 0.2  # of a sound buffer: the most any warning may start late for it
MAX_THREADS = 64  # torch CPU threads: more than a laptop's cores, fewer than crash torch


class CameraConfig(Section):
    """Where frames come from."""

    device: int | str = Field(
        0,
        description="OpenCV camera index (0 = first camera), an existing device path such as /dev/video2, "
        "a stream URL, or an existing video file, folder of images (3 per second) or recorded walk folder, which is then "
        "played as if it were the camera",
    )
    width_px: int = Field(1920, ge=64, le=7680, description="requested capture width in pixels")
    height_px: int = Field(960, ge=64, le=4320, description="requested capture height in pixels")
    fps: float = Field(15.0, gt=0, le=120, description="requested capture rate in frames per second")
    lost_after_s: float = Field(
        1.0, gt=0, le=10, description="no new frame for this long, seconds = camera lost: the fault is declared and the fault sound plays; shorter = faults sooner"
    )
    recover_after_s: float = Field(
        2.0,
        ge=0,
        le=60,
        description="a fault (camera, model or sound device) clears only after this long without a problem, "
        "seconds (for the camera: good frames at least every lost_after_s / 2), so a slow or flickering camera "
        "gives one fault and one recovery, not a stream of both; a fault of the same kind back within 30 s of its "
        "recovery needs twice as long as the last time (up to 8 times this); longer = fewer recoveries announced too early",
    )
    open_timeout_s: float = Field(
        5.0, gt=0, le=60, description="opening the camera and its first frame must take at most this long, seconds, else `walkaid run` refuses to start"
    )
    frozen_after_s: float = Field(
        2.0,
        gt=0,
        le=30,
        description="identical frames for this long, seconds = frozen camera (OpenCV can repeat the last "
        "frame after an unplug; a video may be one still picture), from any source: treated as lost, and a "
        "camera is reopened (again after every further this long while it stays frozen); so are frames that "
        "show nothing for this long, at most 2 s (a covered, dark or overexposed lens), whose last decision holds until then",
    )
    reconnect_min_s: float = Field(0.5, gt=0, le=60, description="first wait before reopening a failed camera, seconds")
    reconnect_max_s: float = Field(5.0, gt=0, le=300, description="longest wait between reopen attempts (backoff), seconds")

    def cross_field_problems(self) -> list[str]:
        if self.reconnect_min_s > self.reconnect_max_s:
            return [f"reconnect_min_s ({self.reconnect_min_s}) must not exceed reconnect_max_s ({self.reconnect_max_s})"]
        return []


class FisheyeConfig(Section):
    """How a camera frame becomes the network's input (one implementation for training, replay and live)."""

    lens: Literal["single", "dual-left", "dual-right"] = Field(
        "single",
        description="single = one fisheye fills the frame; dual-left / dual-right = the left or right "
        "half of a side-by-side dual fisheye frame (e.g. RICOH THETA S)",
    )
    center_x_px: float | None = Field(None, ge=0, description="circle centre x in the lens image, pixels; null = the lens image's centre")
    center_y_px: float | None = Field(None, ge=0, description="circle centre y in the lens image, pixels; null = the lens image's centre")
    radius_px: float | None = Field(None, gt=0, description="circle radius in pixels; null = half the lens image's shorter side")
    rotation_deg: float = Field(0.0, ge=-180, le=180, description="rotate the view counter-clockwise by this many degrees (camera mounted tilted)")
    mask_outside: bool = Field(True, description="black out everything outside the fisheye circle")


class ModelConfig(Section):
    """The network that runs on the laptop."""

    path: str = Field(
        "models/gonet-t.fp32.pt",
        min_length=1,
        description="exported TorchScript model file (walkaid export); a relative path is looked for beside this "
        "config file, then in the working folder, then among the shipped models (the installed package's, else the checkout's models/). models/gonet-t.int8.pt is 4x faster "
        "but is the previous model's int8 copy (the whole lens), not the default's (models/README.md)",
    )
    threads: int = Field(1, ge=1, le=MAX_THREADS, description="CPU threads for inference and the preprocessing (torch and OpenCV)")


class RateConfig(Section):
    """How often the aid looks."""

    inference_hz: float = Field(
        3.0, ge=0.5, le=30, description="inferences per second; the model is trained at 3 Hz, keep it near that"
    )
    watchdog_s: float = Field(
        2.0, ge=0.5, le=30, description="if one loop step hangs this long, seconds (a stuck model or camera driver), a watchdog plays the fault sound"
    )
    max_decision_age_s: float = Field(
        1.0, ge=0.2, le=10, description="a decision made longer than this after its frame was captured, seconds (a computer too slow for "
        "the model) is a fault: its warning would come too late to act on"
    )


SENSITIVITY_PRESETS: dict[str, dict[str, float]] = {
    # Lower t_enter / longer dwell_enter_s = fewer false alarms but later (or missed) warnings. Quiet
    # ends an alarm as standard does: a higher t_exit or longer dwell_exit_s would hold every alarm on
    # into clear walking (the model card: 8.8 false alarms per 10 min on the tuning walks, standard 2.2).
    "quiet": {"t_enter": 0.35, "t_exit": 0.6, "dwell_enter_s": 1.0, "dwell_exit_s": 1.0},
    "standard": {"t_enter": 0.45, "t_exit": 0.6, "dwell_enter_s": 0.6, "dwell_exit_s": 1.0},
    "sensitive": {"t_enter": 0.55, "t_exit": 0.7, "dwell_enter_s": 0.3, "dwell_exit_s": 1.0},
}


class HysteresisConfig(Section):
    """When the way ahead counts as unsafe. A preset sets all four values; any value given here overrides it."""

    sensitivity: Literal["quiet", "standard", "sensitive"] = Field(
        "standard",
        description="quiet = fewer false alarms but later warnings (more misses of brief hazards); standard = the tuned middle; sensitive = earlier warnings and fewer misses but more false alarms",
    )
    t_enter: float | None = Field(
        None, gt=0, lt=1, description="become UNSAFE when p(traversable) stays below this, 0..1; higher = more sensitive (fewer misses, more false alarms)"
    )
    t_exit: float | None = Field(
        None, gt=0, lt=1, description="become SAFE again when p stays above this, 0..1; must exceed t_enter; higher = the warning lasts longer (fewer premature all-clears)"
    )
    dwell_enter_s: float | None = Field(
        None, ge=0, le=10, description="p must stay below t_enter this long, seconds; shorter = more sensitive (earlier warning, more false alarms from one bad frame)"
    )
    dwell_exit_s: float | None = Field(
        None, ge=0, le=30, description="p must stay above t_exit this long before the all-clear, seconds; longer = keeps warning longer (fewer flickering warnings)"
    )

    def resolved(self) -> dict[str, float]:
        """The four effective values: the preset, with any explicit value on top."""
        values = dict(SENSITIVITY_PRESETS[self.sensitivity])
        for key in values:
            if getattr(self, key) is not None:
                values[key] = getattr(self, key)
        return values

    def cross_field_problems(self) -> list[str]:
        v = self.resolved()

        def told(key: str) -> str:  # a value the caregiver did not write is named as the preset's
            return f"{v[key]:g}" if getattr(self, key) is not None else f"{v[key]:g} from sensitivity: {self.sensitivity}"

        if not v["t_enter"] < v["t_exit"]:
            return [f"t_enter ({told('t_enter')}) must be below t_exit ({told('t_exit')})"]
        return []


class AudioConfig(Section):
    """What the wearer hears."""

    backend: Literal["auto", "sounddevice", "simpleaudio", "command", "recording", "none"] = Field(
        "auto",
        description="auto = the first audible output that opens: sounddevice, simpleaudio, then a player command "
        "(aplay, paplay, pw-play); naming an audible one tries it first. `walkaid run` refuses to start when none "
        "opens. recording = only write a WAV file (tests, benchmarks); none = play nothing (measuring with "
        "`walkaid bench`; `walkaid run` refuses it)",
    )
    device: int | str | None = Field(None, description="output device name or index for sounddevice; null = system default")
    volume: float = Field(
        0.8, ge=MIN_VOLUME, le=1, description=f"master volume, {MIN_VOLUME} to 1 (full scale); lower is refused, as the fault sound must stay audible"
    )
    sample_rate_hz: int = Field(44100, ge=8000, le=96000, description="output sample rate, Hz (the sounds are resampled to it)")
    recording_path: str | None = Field(
        None,
        min_length=1,
        description="WAV file written by the recording backend (a relative path is beside this config file); it must "
        "not exist (a recording is never overwritten); null = a new file in the cache folder's audio/ (~/.cache/walkaid, or $WALKAID_CACHE, or "
        "$XDG_CACHE_HOME/walkaid)",
    )
    stall_after_s: float = Field(
        0.5, ge=0.05, le=5, description="a sound device call that takes longer, or a stream that stops asking for samples this long, seconds = the device is lost: a fault, and it is reopened (a device under it that starts 3 of 4 sounds over 0.5 s late is a fault too, \"sound output slow\", until 4 in a row start on time)"
    )
    reopen_min_s: float = Field(0.5, gt=0, le=60, description="first wait before reopening a lost sound device, seconds")
    reopen_max_s: float = Field(5.0, gt=0, le=300, description="longest wait between attempts to reopen the sound device, seconds (backoff)")
    hazard_repeat_s: float = Field(
        2.0, ge=1.0, le=10, description="repeat the hazard sound this often while unsafe, seconds (half this once escalated, until settle_after_s); shorter = more insistent"
    )
    escalate_after_s: float = Field(
        4.0, ge=0, le=60, description="UNSAFE this long in one hazard, seconds (clear spells within cooldown_s do not count): repeat twice as fast; shorter = escalates sooner"
    )
    urgent_after_s: float = Field(
        8.0, ge=0, le=120, description="UNSAFE this long in one hazard, seconds (clear spells within cooldown_s do not count): switch to the distinct urgent sound; shorter = escalates sooner"
    )
    settle_after_s: float = Field(
        30.0, ge=0, le=600, description="UNSAFE this long in one hazard, seconds (and never before urgent_after_s): the urgent "
        "sound goes back to repeating every hazard_repeat_s (a wearer stopped at a wall is still told, but not every "
        "second for minutes); 0 = never"
    )
    cooldown_s: float = Field(
        3.0,
        ge=0,
        le=10,  # after longer, clear walking has carried the wearer past it: what comes is a new hazard, not "stop"
        description="a hazard that returns within this many seconds of the all-clear counts as the same "
        "hazard: its warning keeps the repeat rhythm (never sooner than the current repeat interval after the last one) "
        "and its UNSAFE time keeps adding up towards escalation, so a flickering hazard cannot chatter (guards against alarm "
        "fatigue; it never holds a warning back longer than hazard_repeat_s); 0 = every return warns at once",
    )
    fault_repeat_s: float = Field(
        5.0, ge=1, le=60, description="repeat the fault sound this often while a fault lasts (camera lost, model error, sound output lost or slow), seconds; shorter = harder to miss"
    )
    sounds_dir: str | None = Field(
        None, description="folder with the warning WAV files (see sounds/README.md; a relative path is looked for beside this config "
        "file, then in the working folder); null = the sounds/ folder shipped with walkaid"
    )
    block_frames: int = Field(
        512, ge=64, le=8192, description=f"sounddevice buffer size in samples, at most {MAX_BLOCK_S * 1000:.0f} ms of "
        "sample_rate_hz; smaller = a warning starts sooner but costs more CPU"
    )
    alive_tick_s: float = Field(
        0.0, ge=0, le=600, description="play a soft tick this often to show the aid is running, seconds (2 or more); 0 = off"
    )
    directional_cue: bool = Field(
        False,
        description="pan the hazard sound towards the side where the obstacle seems to be (off until "
        "`walkaid tune-pan --walks ...` shows it points the right way >= 80% of the time, and more often than a constant pan)",
    )
    pan_strength: float = Field(
        1.0, ge=0, le=1, description="how far the directional cue pans: 0 = always centred, 1 = fully to one ear when the residual is all on one side"
    )

    def cross_field_problems(self) -> list[str]:
        problems = []
        if self.reopen_min_s > self.reopen_max_s:
            problems.append(f"reopen_min_s ({self.reopen_min_s}) must not exceed reopen_max_s ({self.reopen_max_s})")
        if self.urgent_after_s < self.escalate_after_s:
            problems.append(f"urgent_after_s ({self.urgent_after_s}) must not be below escalate_after_s ({self.escalate_after_s})")
        if "settle_after_s" in self.model_fields_set and 0 < self.settle_after_s < self.urgent_after_s:
            problems.append(f"settle_after_s ({self.settle_after_s}) must be 0 (never) or at least urgent_after_s ({self.urgent_after_s})")
        block_s, limit_s = self.block_frames / self.sample_rate_hz, min(MAX_BLOCK_S, self.stall_after_s / 2)
        # sounddevice's stream (auto tries it first): every sound may start a block late, and a slower one looks stalled
        if self.backend in ("auto", "sounddevice") and block_s > limit_s:
            problems.append(f"block_frames ({self.block_frames}) at sample_rate_hz ({self.sample_rate_hz}) is "
                            f"{1000 * block_s:.1f} ms a block, and every warning may start that late: at most "
                            f"{1000 * limit_s:.1f} ms (the lesser of {1000 * MAX_BLOCK_S:.0f} ms and half of stall_after_s); "
                            "a smaller block_frames or a higher sample_rate_hz")
        if 0 < self.alive_tick_s < 2:  # one key, but a range with a hole in it: pydantic's bounds cannot say it
            problems.append(f"alive_tick_s ({self.alive_tick_s}) must be 0 (off) or at least 2 seconds (a tick more often is a buzz)")
        return problems


EVENT_LOG_AUTO = "auto"


class LoggingConfig(Section):
    """The event log (JSON lines) and console logging."""

    level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = Field("INFO", description="console log level")
    event_log: str | None = Field(
        EVENT_LOG_AUTO, min_length=1, description="JSON-lines event log file (a relative path is beside this config file); auto = walkaid-events.jsonl in the walkaid cache folder (~/.cache/walkaid), never the current folder; null = none"
    )
    max_bytes: int = Field(10_000_000, ge=10_000, le=10_000_000_000, description="rotate the live event log at this size, bytes (a replay's own events.jsonl is never rotated)")
    backups: int = Field(5, ge=0, le=100, description="rotated event logs kept")
    record_queue_frames: int = Field(
        30, ge=1, le=1000, description="`walkaid run --record`: frames waiting for the disk at most; beyond that frames are dropped (and counted), never the warnings delayed"
    )


class WalkaidConfig(Section):
    """The whole application config (one YAML file)."""

    camera: CameraConfig = Field(default_factory=CameraConfig)
    fisheye: FisheyeConfig = Field(default_factory=FisheyeConfig)
    model: ModelConfig = Field(default_factory=ModelConfig)
    rate: RateConfig = Field(default_factory=RateConfig)
    hysteresis: HysteresisConfig = Field(default_factory=HysteresisConfig)
    audio: AudioConfig = Field(default_factory=AudioConfig)
    logging: LoggingConfig = Field(default_factory=LoggingConfig)


# --------------------------------------------------------------------------- loading


WHAT = "a walkaid config"
# Top-level sections only a training config (walkaid.train.config) has.
TRAINING_ONLY_KEYS = frozenset({"gan", "invgen", "classifier", "reannotate", "temporal", "augment", "checkpoint"})


# The files a config names that must already exist. A relative one is looked for beside the config
# file first, so a caregiver's home.yaml next to its models/ folder works from any folder; then as
# given (the working folder; for models/ and sounds/, the shipped ones).
INPUT_PATH_KEYS = (("model", "path"), ("audio", "sounds_dir"), ("camera", "device"))
# The files a config has walkaid write: a relative one is always beside the config file (never the
# working folder, which changes with where the command is typed).
OUTPUT_PATH_KEYS = (("audio", "recording_path"), ("logging", "event_log"))


def beside_config(data: Any, config_dir: Path | None) -> Any:
    """``data`` with each relative input path (:data:`INPUT_PATH_KEYS`) that exists beside the config made that
    path, and each relative output path (:data:`OUTPUT_PATH_KEYS`) put there."""
    if config_dir is None or not isinstance(data, dict):
        return data
    out = dict(data)
    for section, key in INPUT_PATH_KEYS + OUTPUT_PATH_KEYS:
        given = out.get(section)
        value = given.get(key) if isinstance(given, dict) else None
        if not isinstance(value, str) or not value or os.path.isabs(value) or (key, value) == ("event_log", EVENT_LOG_AUTO):
            continue
        candidate = config_dir / value
        if (section, key) in OUTPUT_PATH_KEYS or _exists(candidate):
            out[section] = {**given, key: str(candidate)}
    return out


def _exists(path: Path) -> bool:
    try:
        return path.exists()
    except OSError:  # a name too long: the value's own check says so
        return False


def check_config_text(text: str | bytes, source: str = "<config>", config_dir: Path | None = None,
                      camera_device: str | int | None = None) -> Checked[WalkaidConfig]:
    """Every problem of YAML text as a walkaid config, listed at once (a file that is no YAML: a :class:`ConfigError`).

    The keys' values, each section's keys against each other (where each of them is valid), and
    what must exist on this computer (the camera, the sounds folder; where that key is valid).
    ``camera_device`` (``walkaid run --camera``) replaces the file's ``camera.device``, which is then
    not checked: the command checks what it opens.
    """
    duplicates: list[Problem] = []  # listed with every other problem, not instead of them
    data, lines = read_yaml(text, source, WalkaidConfig, WHAT, duplicates)
    # one line, not a line per unknown key, none of them the point
    refuse_another_kind(data, source, WHAT, "`walkaid config default` writes one", list(WalkaidConfig.model_fields), "section",
                        (TRAINING_ONLY_KEYS, "a training config (for `walkaid train --config`)"))
    data = beside_config(data, config_dir)
    if camera_device is not None and isinstance(data, dict) and isinstance(data.get("camera") or {}, dict):
        data = {**data, "camera": {**(data.get("camera") or {}), "device": camera_device}}
    checked = check(WalkaidConfig, data, lines, source)
    if ("camera", "device") in checked.valid and camera_device is None:
        from walkaid.runtime.inputs import input_problem  # the same answer as `walkaid run`'s

        device = checked.valid[("camera", "device")]
        problem = input_problem(device)
        if problem is not None:
            checked.add(("camera", "device"), f"{device!r}: {problem}")
    sounds = checked.valid.get(("audio", "sounds_dir"))
    if sounds is not None and not os.path.isdir(sounds):  # its files: walkaid.runtime.sounds.check_sounds_dir
        checked.add(("audio", "sounds_dir"), f"{sounds!r}: no such folder (a folder of the warning WAV files, see "
                                             "sounds/README.md; null = the sounds shipped with walkaid)")
    checked.add_problems(duplicates + replaced_value_problems(WalkaidConfig, data, lines, duplicates))
    return checked


def parse_config(text: str | bytes, source: str = "<config>") -> WalkaidConfig:
    """Validate YAML text. An empty document is the default config."""
    return check_config_text(text, source).raise_if_any()


def check_config(path: str | Path, camera_device: str | int | None = None) -> Checked[WalkaidConfig]:
    """:func:`check_config_text` of a file, ``"-"`` = standard input (a file that cannot be read: a :class:`ConfigError`)."""
    if str(path) == "-":
        return check_config_text(sys.stdin.buffer.read(MAX_CONFIG_BYTES + 1), "<stdin>", camera_device=camera_device)
    raw = read_config_file(path, WHAT, f"`walkaid config default > {Path(path).name}` writes one")
    return check_config_text(raw, str(Path(path)), config_dir=Path(path).resolve().parent,  # a link: beside its target
                             camera_device=camera_device)


def load_config(path: str | Path | None, camera_device: str | int | None = None) -> WalkaidConfig:
    """Load a config file; ``None`` gives the defaults and ``"-"`` reads standard input. ``camera_device``
    (``walkaid run --camera``) replaces the config's ``camera.device``."""
    config = WalkaidConfig() if path is None else check_config(path, camera_device).raise_if_any()
    if camera_device is not None:
        config.camera.device = camera_device
    return config


# --------------------------------------------------------------------------- the commented default


def default_config_text() -> str:
    """The default config as YAML, every key commented with its meaning, unit and bounds."""
    header = [
        "# walkaid configuration. Every key is optional: a missing key takes the value shown.",
        "# Check a file with `walkaid config check FILE`.",
        "",
    ]
    presets = [f"preset {name}: " + ", ".join(f"{k}={v}" for k, v in preset.items()) for name, preset in SENSITIVITY_PRESETS.items()]
    return commented_yaml(WalkaidConfig(), header, notes={"hysteresis": presets})
