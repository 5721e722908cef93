"""The application's one YAML config, validated into typed, strict objects.

Every field has a default, bounds and a description naming its unit and, where it matters,
which direction makes the aid *more sensitive* (more warnings, fewer missed hazards, more
false alarms). Unknown keys are errors: a typo must never silently fall back to a default.

``load_config(path)`` returns a :class:`WalkaidConfig` or raises :class:`ConfigError`, whose
``problems`` are one line each: ``file:line: key.path: bad value -> what is allowed``.

The file is read defensively, as it may come from anywhere: at most :data:`MAX_CONFIG_BYTES`,
no YAML aliases (an alias bomb expands exponentially), no duplicate keys (a second section
would silently replace the first), and every number finite.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from walkaid.errors import UserError


# A walkaid config is a few kilobytes; anything much larger is a mistake or an attack.
MAX_CONFIG_BYTES = 256 * 1024
# Below this master volume the fault sound may go unheard, so the config is refused.
MIN_VOLUME = 0.2


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, validate_assignment=True, allow_inf_nan=False)


class CameraConfig(_Section):
    """Where frames come from."""

    device: int | str = Field(
        0,
        description="OpenCV camera index (0 = first camera), an existing device path such as /dev/video2, "
        "a stream URL, or an existing video file or recorded walk folder, which is then played as if it were the camera",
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
        "gives one fault and one recovery, not a stream of both; longer = fewer recoveries announced too early",
    )
    open_timeout_s: float = Field(
        5.0, gt=0, le=60, description="opening the camera and its first frame must take at most this long, seconds, else `walkaid run` refuses to start"
    )
    frozen_after_s: float = Field(
        2.0,
        gt=0,
        le=30,
        description="identical frames for this long, seconds = frozen camera (OpenCV can repeat the last "
        "frame after an unplug; a video may be one still picture), from any source: treated as lost",
    )
    reconnect_min_s: float = Field(0.5, gt=0, le=60, description="first wait before reopening a failed camera")
    reconnect_max_s: float = Field(5.0, gt=0, le=300, description="longest wait between reopen attempts (backoff)")

    @model_validator(mode="after")
    def _backoff_order(self) -> "CameraConfig":
        if self.reconnect_min_s > self.reconnect_max_s:
            raise ValueError(
                f"reconnect_min_s ({self.reconnect_min_s}) must not exceed reconnect_max_s ({self.reconnect_max_s})"
            )
        return self


class FisheyeConfig(_Section):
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


class ModelConfig(_Section):
    """The network that runs on the laptop."""

    path: str = Field(
        "models/gonet-t.fp32.pt",
        description="exported TorchScript model file (walkaid export); a relative path not found in the "
        "working folder is looked up in the walkaid checkout's models/. models/gonet-t.int8.pt is 4x faster "
        "but agrees with the float model less closely than verified exports should (models/README.md)",
    )
    threads: int = Field(1, ge=1, le=64, description="CPU threads for inference")


class RateConfig(_Section):
    """How often the aid looks."""

    inference_hz: float = Field(
        3.0, ge=0.5, le=30, description="inferences per second; the model is trained at 3 Hz, keep it near that"
    )
    watchdog_s: float = Field(
        2.0, ge=0.5, le=30, description="if one loop step hangs this long (a stuck model or camera driver), a watchdog plays the fault sound"
    )


SENSITIVITY_PRESETS: dict[str, dict[str, float]] = {
    # Lower t_enter / longer dwell_enter_s = fewer false alarms but later (or missed) warnings.
    "quiet": {"t_enter": 0.35, "t_exit": 0.65, "dwell_enter_s": 1.0, "dwell_exit_s": 1.5},
    "standard": {"t_enter": 0.45, "t_exit": 0.6, "dwell_enter_s": 0.6, "dwell_exit_s": 1.0},
    "sensitive": {"t_enter": 0.55, "t_exit": 0.7, "dwell_enter_s": 0.3, "dwell_exit_s": 1.0},
}


class HysteresisConfig(_Section):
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

    @model_validator(mode="after")
    def _thresholds_in_order(self) -> "HysteresisConfig":
        v = self.resolved()
        if not v["t_enter"] < v["t_exit"]:
            raise ValueError(f"t_enter ({v['t_enter']}) must be below t_exit ({v['t_exit']})")
        return self


class AudioConfig(_Section):
    """What the wearer hears."""

    backend: Literal["auto", "sounddevice", "simpleaudio", "command", "recording", "none"] = Field(
        "auto",
        description="auto = the first audible output that opens: sounddevice, simpleaudio, then a player command "
        "(aplay, paplay, pw-play); naming an audible one tries it first. `walkaid run` refuses to start when none "
        "opens. recording = only write a WAV file (tests, benchmarks); none = play nothing (measuring)",
    )
    device: int | str | None = Field(None, description="output device name or index for sounddevice; null = system default")
    volume: float = Field(
        0.8, ge=MIN_VOLUME, le=1, description=f"master volume, {MIN_VOLUME} to 1 (full scale); lower is refused, as the fault sound must stay audible"
    )
    sample_rate_hz: int = Field(44100, ge=8000, le=96000, description="output sample rate")
    recording_path: str | None = Field(
        None,
        description="WAV file written by the recording backend; it must not exist (a recording is never "
        "overwritten); null = a new file under ~/.cache/walkaid/audio/",
    )
    stall_after_s: float = Field(
        0.5, ge=0.05, le=5, description="a sound device call that takes longer, or a stream that stops asking for samples this long, seconds = the device is lost: a fault, and it is reopened"
    )
    reopen_min_s: float = Field(0.5, gt=0, le=60, description="first wait before reopening a lost sound device, seconds")
    reopen_max_s: float = Field(5.0, gt=0, le=300, description="longest wait between attempts to reopen the sound device, seconds (backoff)")
    hazard_repeat_s: float = Field(
        2.0, ge=0.3, le=30, description="repeat the hazard sound this often while unsafe, seconds; shorter = more insistent"
    )
    escalate_after_s: float = Field(
        4.0, ge=0, le=60, description="unsafe this long, seconds: repeat twice as fast; shorter = escalates sooner"
    )
    urgent_after_s: float = Field(
        8.0, ge=0, le=120, description="unsafe this long, seconds: switch to the distinct urgent sound; shorter = escalates sooner"
    )
    cooldown_s: float = Field(
        3.0,
        ge=0,
        le=60,
        description="a hazard that returns within this many seconds of the all-clear counts as the same "
        "hazard: its warning keeps the repeat rhythm (never sooner than hazard_repeat_s after the last one) "
        "and its escalation keeps counting, so a flickering hazard cannot chatter (guards against alarm "
        "fatigue; it never holds a warning back longer than hazard_repeat_s); 0 = every return warns at once",
    )
    fault_repeat_s: float = Field(
        5.0, ge=1, le=60, description="repeat the fault sound this often while a fault lasts (camera lost, model error, sound output lost); shorter = harder to miss"
    )
    sounds_dir: str | None = Field(
        None, description="folder with the warning WAV files (see sounds/README.md); null = the sounds/ folder shipped with walkaid"
    )
    block_frames: int = Field(
        512, ge=64, le=8192, description="sounddevice buffer size in samples; smaller = a warning starts sooner but costs more CPU"
    )
    alive_tick_s: float = Field(
        0.0, ge=0, le=600, description="play a soft tick this often to show the aid is running; 0 = off"
    )
    directional_cue: bool = Field(
        False,
        description="pan the hazard sound towards the side where the obstacle seems to be (off until "
        "`walkaid run --measure-pan` shows it points the right way >= 80% of the time)",
    )
    pan_strength: float = Field(
        1.0, ge=0, le=1, description="how far the directional cue pans: 0 = always centred, 1 = fully to one ear when the residual is all on one side"
    )

    @model_validator(mode="after")
    def _escalation_order(self) -> "AudioConfig":
        if self.reopen_min_s > self.reopen_max_s:
            raise ValueError(f"reopen_min_s ({self.reopen_min_s}) must not exceed reopen_max_s ({self.reopen_max_s})")
        if self.urgent_after_s < self.escalate_after_s:
            raise ValueError(
                f"urgent_after_s ({self.urgent_after_s}) must not be below escalate_after_s ({self.escalate_after_s})"
            )
        return self


class LoggingConfig(_Section):
    """The event log (JSON lines) and console logging."""

    level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = Field("INFO", description="console log level")
    event_log: str | None = Field("walkaid-events.jsonl", description="JSON-lines event log file; null = none")
    max_bytes: int = Field(10_000_000, ge=10_000, le=10_000_000_000, description="rotate the event log at this size, bytes")
    backups: int = Field(5, ge=0, le=100, description="rotated event logs kept")
    record_queue_frames: int = Field(
        30, ge=1, le=1000, description="`walkaid run --record`: frames waiting for the disk at most; beyond that frames are dropped (and counted), never the warnings delayed"
    )


class WalkaidConfig(_Section):
    """The whole application config (one YAML file)."""

    camera: CameraConfig = Field(default_factory=CameraConfig)
    fisheye: FisheyeConfig = Field(default_factory=FisheyeConfig)
    model: ModelConfig = Field(default_factory=ModelConfig)
    rate: RateConfig = Field(default_factory=RateConfig)
    hysteresis: HysteresisConfig = Field(default_factory=HysteresisConfig)
    audio: AudioConfig = Field(default_factory=AudioConfig)
    logging: LoggingConfig = Field(default_factory=LoggingConfig)


# --------------------------------------------------------------------------- loading


class ConfigError(UserError):
    """Invalid config: ``problems`` holds one line per problem."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = problems
        super().__init__("\n".join(problems) if problems else f"{source}: invalid config")


_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _key_name(path: tuple) -> str:
    return ".".join(str(p) for p in path) or "(top level)"


def _line_index(node: yaml.Node, source: str) -> dict[tuple, int]:
    """Map each key path of a composed YAML document to its 1-based line number.

    Refuses (:class:`ConfigError`) a key given twice in one mapping, naming both lines.
    """
    out: dict[tuple, int] = {}
    stack: list[tuple[yaml.Node, tuple]] = [(node, ())]
    while stack:
        current, path = stack.pop()
        if isinstance(current, yaml.MappingNode):
            first_line: dict[Any, int] = {}
            for key_node, value_node in current.value:
                key_path = path + (key_node.value,)
                line = key_node.start_mark.line + 1
                if key_node.value in first_line:
                    raise ConfigError(source, [f"{source}:{line}: {_key_name(key_path)}: duplicate key (first given at line "
                                               f"{first_line[key_node.value]}); give each key once"])
                first_line[key_node.value] = line
                out[key_path] = line
                stack.append((value_node, key_path))
        elif isinstance(current, yaml.SequenceNode):
            for i, item in enumerate(current.value):
                out[path + (i,)] = item.start_mark.line + 1
                stack.append((item, path + (i,)))
    return out


def _refuse_aliases(text: str, source: str) -> None:
    """A YAML alias shares a node, and nested aliases expand exponentially: refused before composing."""
    for event in yaml.parse(text, Loader=_Loader):
        if isinstance(event, yaml.AliasEvent):
            raise ConfigError(source, [f"{source}:{event.start_mark.line + 1}: YAML aliases (*{event.anchor}) are not "
                                       "allowed in a walkaid config; write the value out"])


def camera_device_problem(device: int | str) -> str | None:
    """Why ``camera.device`` names nothing usable here, or None.

    Allowed: a camera index, a stream URL, an existing device (``/dev/...``) or an existing
    video file or recorded-walk folder. Shared by ``config check`` and ``walkaid run``.
    """
    if isinstance(device, int):
        return None if device >= 0 else f"{device} is not allowed: a camera index is 0 or more"
    if device.isdigit() or re.match(r"^[a-z][a-z0-9+.-]*://", device):
        return None
    if os.path.exists(device):
        return None
    if device.startswith("/dev/"):
        return f"{device!r}: no such device (a camera index such as 0, an existing /dev/videoN, a video file or a walk folder)"
    return (f"{device!r}: no such file, folder or device (a camera index such as 0, an existing /dev/videoN, "
            "a video file or a walk folder)")


def _allowed(section: type[BaseModel] | None, field: str | None) -> str:
    if section is None:
        return ""
    if field is None or field not in section.model_fields:
        return "allowed keys: " + ", ".join(section.model_fields)
    return ""


def _model_at(path: tuple) -> type[BaseModel] | None:
    """The pydantic model class that owns the mapping at ``path`` (for 'allowed keys')."""
    model: type[BaseModel] = WalkaidConfig
    for key in path:
        field = model.model_fields.get(str(key))
        annotation = getattr(field, "annotation", None) if field else None
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            model = annotation
        else:
            return None
    return model


def _describe(error: dict[str, Any], lines: dict[tuple, int], source: str) -> str:
    loc = tuple(part for part in error["loc"] if not (isinstance(part, str) and part.startswith("function-")))
    # pydantic reports union members as extra loc parts ('int', 'str'); drop what is not a real key.
    real: list = []
    model: type[BaseModel] | None = WalkaidConfig
    for part in loc:
        if model is not None and isinstance(part, str) and (part in model.model_fields or error["type"] == "extra_forbidden"):
            real.append(part)
            model = _model_at(tuple(real))
        elif isinstance(part, int):
            real.append(part)
    key = ".".join(str(p) for p in real) or "(top level)"
    line = None
    for n in range(len(real), 0, -1):
        if tuple(real[:n]) in lines:
            line = lines[tuple(real[:n])]
            break
    where = f"{source}:{line}" if line else source
    if error["type"] == "extra_forbidden":
        parent = _model_at(tuple(real[:-1]))
        allowed = ", ".join(parent.model_fields) if parent else ""
        return f"{where}: {key}: unknown key (allowed here: {allowed})"
    value = error.get("input")
    shown = repr(value) if not isinstance(value, dict) else "a mapping"
    if len(shown) > 60:
        shown = shown[:57] + "..."
    message = error["msg"]
    if message.startswith("Value error, "):
        message = message[len("Value error, "):]
    description = ""
    owner = _model_at(tuple(real[:-1])) if real else None
    if owner is not None and real and str(real[-1]) in owner.model_fields:
        description = owner.model_fields[str(real[-1])].description or ""
    hint = f" ({description})" if description and error["type"] != "value_error" else ""
    if error["type"] == "value_error" or error["type"] == "model_type" and not real:
        return f"{where}: {key}: {message}"
    return f"{where}: {key}: {shown} is not allowed: {message}{hint}"


def parse_config(text: str | bytes, source: str = "<config>") -> WalkaidConfig:
    """Validate YAML text. An empty document is the default config."""
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise ConfigError(source, [f"{source}: not a text file (a walkaid config is UTF-8 YAML)"]) from None
    if "\x00" in text:
        raise ConfigError(source, [f"{source}: not a text file (a walkaid config is UTF-8 YAML)"])
    if len(text) > MAX_CONFIG_BYTES:
        raise ConfigError(source, [f"{source}: {len(text)} characters; a walkaid config is at most {MAX_CONFIG_BYTES} bytes"])
    try:
        _refuse_aliases(text, source)
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            lines = _line_index(node, source) if node is not None else {}
            data = loader.construct_document(node) if node is not None else None
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{source}:{mark.line + 1}" if mark else source
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(source, [f"{where}: not valid YAML: {problem}"]) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        kind = type(data).__name__
        raise ConfigError(
            source,
            [f"{source}:1: the config must be a mapping of sections (allowed: {', '.join(WalkaidConfig.model_fields)}), not a {kind}"],
        )
    try:
        config = WalkaidConfig.model_validate(data)
    except ValidationError as exc:
        problems: list[str] = []
        for error in exc.errors():
            line = _describe(error, lines, source)
            # A union (e.g. `int | str`) reports one error per member: keep one line per key.
            head = line.split(" is not allowed: ")[0]
            same = [i for i, p in enumerate(problems) if p.split(" is not allowed: ")[0] == head]
            if same and " is not allowed: " in line:
                i = same[0]
                extra = line.split(" is not allowed: ")[1].split(" (")[0].replace("Input should be ", "")
                problems[i] = problems[i].replace(" (", f" or {extra} (", 1) if " (" in problems[i] else problems[i] + f" or {extra}"
            else:
                problems.append(line)
        raise ConfigError(source, problems) from None
    problem = camera_device_problem(config.camera.device)
    if problem is not None:
        line = lines.get(("camera", "device"))
        raise ConfigError(source, [f"{source}:{line}: camera.device: {problem}" if line else f"{source}: camera.device: {problem}"])
    return config


def load_config(path: str | Path | None) -> WalkaidConfig:
    """Load a config file; ``None`` gives the defaults and ``"-"`` reads standard input."""
    if path is None:
        return WalkaidConfig()
    if str(path) == "-":
        return parse_config(sys.stdin.buffer.read(MAX_CONFIG_BYTES + 1), "<stdin>")
    p = Path(path)
    if not p.exists():
        raise ConfigError(str(p), [f"{p}: no such config file (`walkaid config default > {p.name}` writes one)"])
    if p.is_dir():
        raise ConfigError(str(p), [f"{p}: is a folder, not a config file"])
    try:
        size = p.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(str(p), [f"{p}: {size} bytes; a walkaid config is at most {MAX_CONFIG_BYTES} bytes"])
        with open(p, "rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(str(p), [f"{p}: cannot read: {exc.strerror}"]) from None
    return parse_config(raw, str(p))


# --------------------------------------------------------------------------- the commented default


def _yaml_scalar(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def default_config_text() -> str:
    """The default config as YAML, every key commented with its meaning, unit and bounds."""
    lines = [
        "# walkaid configuration. Every key is optional: a missing key takes the value shown.",
        "# Check a file with `walkaid config check FILE`.",
        "",
    ]
    defaults = WalkaidConfig()
    for section_name, section_field in WalkaidConfig.model_fields.items():
        section = getattr(defaults, section_name)
        lines.append(f"{section_name}:")
        doc = (type(section).__doc__ or "").strip().splitlines()[0]
        lines.insert(len(lines) - 1, f"# {doc}")
        if section_name == "hysteresis":
            for name, preset in SENSITIVITY_PRESETS.items():
                shown = ", ".join(f"{k}={v}" for k, v in preset.items())
                lines.append(f"  # preset {name}: {shown}")
        for name, field in type(section).model_fields.items():
            bounds = []
            for meta in field.metadata:
                for attr, sym in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
                    if getattr(meta, attr, None) is not None:
                        bounds.append(f"{sym} {getattr(meta, attr)}")
            suffix = f" [{', '.join(bounds)}]" if bounds else ""
            lines.append(f"  # {field.description}{suffix}")
            lines.append(f"  {name}: {_yaml_scalar(getattr(section, name))}")
        lines.append("")
    return "\n".join(lines)
