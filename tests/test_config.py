import shutil
import subprocess
import sys

import pytest
import yaml

from walkaid.config import SENSITIVITY_PRESETS, ConfigError, HysteresisConfig, WalkaidConfig, default_config_text, load_config, parse_config


def test_default_config_round_trips():
    text = default_config_text()
    assert parse_config(text) == WalkaidConfig()
    # every section and every key appears, each with a comment above it
    data = yaml.safe_load(text)
    assert set(data) == set(WalkaidConfig.model_fields)
    for section, fields in data.items():
        assert set(fields) == set(type(getattr(WalkaidConfig(), section)).model_fields)
    lines = text.splitlines()
    keyed = [i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    assert len(keyed) == len(data) + sum(len(fields) for fields in data.values())  # one line per section and key
    for i in keyed:
        assert lines[i - 1].lstrip().startswith("# ") and len(lines[i - 1].strip()) > 3, f"no comment above {lines[i]!r}"


def test_empty_file_is_the_default(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("")
    assert load_config(path) == WalkaidConfig()


@pytest.mark.parametrize("preset", sorted(SENSITIVITY_PRESETS))
def test_presets_resolve_and_explicit_values_override(preset):
    cfg = parse_config(f"hysteresis: {{sensitivity: {preset}}}")
    assert cfg.hysteresis.resolved() == SENSITIVITY_PRESETS[preset]
    cfg = parse_config(f"hysteresis: {{sensitivity: {preset}, dwell_enter_s: 0.9}}")
    assert cfg.hysteresis.resolved()["dwell_enter_s"] == 0.9
    assert cfg.hysteresis.resolved()["t_enter"] == SENSITIVITY_PRESETS[preset]["t_enter"]


def test_sensitive_preset_warns_earlier_than_quiet():
    quiet, sensitive = SENSITIVITY_PRESETS["quiet"], SENSITIVITY_PRESETS["sensitive"]
    assert sensitive["t_enter"] > quiet["t_enter"]
    assert sensitive["dwell_enter_s"] < quiet["dwell_enter_s"]


MALFORMED = {
    "unknown key": ("camra:\n  fps: 3\n", "camra: unknown key"),
    "unknown nested key": ("audio:\n  volum: 0.5\n", "audio.volum: unknown key"),
    "wrong type": ("audio:\n  volume: loud\n", "audio.volume: 'loud'"),
    "out of range": ("audio:\n  volume: 1.5\n", "audio.volume: 1.5"),
    "negative rate": ("rate:\n  inference_hz: -3\n", "rate.inference_hz: -3"),
    "thresholds in wrong order": ("hysteresis:\n  t_enter: 0.8\n  t_exit: 0.4\n", "t_enter (0.8) must be below t_exit (0.4)"),
    "preset order broken by one override": ("hysteresis:\n  sensitivity: quiet\n  t_exit: 0.3\n",
                                            "t_enter (0.35 from sensitivity: quiet) must be below t_exit (0.3)"),
    "unknown preset": ("hysteresis:\n  sensitivity: loud\n", "hysteresis.sensitivity: 'loud'"),
    "list instead of mapping": ("- camera\n- audio\n", "must be a mapping of sections"),
    "section is a scalar": ("camera: 5\n", "camera: 5"),
    "scalar document": ("hello\n", "must be a mapping of sections"),
    "invalid yaml": ("camera: {fps: [\n", "not valid YAML"),
    "tabs": ("camera:\n\tfps: 3\n", "not valid YAML: found character that cannot start any token (a tab: indent with spaces"),
    "indent": ("camera:\n  fps: 3\n   device: 0\n", "(check the indentation: a section's keys are indented by the same"),
    "escalation order": ("audio:\n  escalate_after_s: 10\n  urgent_after_s: 5\n", "urgent_after_s (5.0) must not be below"),
    "backoff order": ("camera:\n  reconnect_min_s: 9\n  reconnect_max_s: 2\n", "reconnect_min_s (9.0) must not exceed"),
    "list for a number": ("camera:\n  device: [0, 1]\n", "camera.device"),
    "boolean where a number": ("rate:\n  inference_hz: yes\n", "rate.inference_hz"),
    "infinite float": ("fisheye:\n  radius_px: .inf\n", "fisheye.radius_px: inf is not allowed"),
    "not a number": ("camera:\n  lost_after_s: .nan\n", "camera.lost_after_s: nan is not allowed"),
    "muted": ("audio:\n  volume: 0\n", "audio.volume: 0 is not allowed: Input should be greater than or equal to 0.2"),
    "duplicate section": ("camera:\n  fps: 3\naudio:\n  volume: 0.5\ncamera:\n  fps: 5\n",
                          ":5: camera: duplicate key (first given at line 1)"),
    "duplicate key": ("camera:\n  fps: 3\n  fps: 5\n", ":3: camera.fps: duplicate key (first given at line 2)"),
    "alias": ("camera: &c {fps: 3}\nother: *c\n", ":2: YAML aliases (*c) are not allowed"),
    "a list as a key": ("[a, b]: c\n", ":1: (top level): a key must be a plain name, not a list or a mapping"),
    "a mapping as a key": ("camera:\n  {x: 1}: 2\n", ":2: camera: a key must be a plain name"),
    "no such sounds folder": ("audio:\n  sounds_dir: /nonexistent-sounds\n", ":2: audio.sounds_dir: '/nonexistent-sounds': no such folder"),
    "no such camera": ("camera:\n  device: fast\n", ":2: camera.device: 'fast': no such file, folder or device"),
    "empty camera": ("camera:\n  device: ''\n", ":2: camera.device: '': empty: no camera"),  # was the current folder
    "empty event log": ("logging:\n  event_log: ''\n", ":2: logging.event_log: '' is not allowed"),
    "empty recording": ("audio:\n  recording_path: ''\n", ":2: audio.recording_path: '' is not allowed"),
    "no such device": ("camera:\n  device: /dev/video-none\n", "'/dev/video-none': no such device"),
    "negative index": ("camera:\n  device: -1\n", "a camera index is 0 or more"),
    "reopen order": ("audio:\n  reopen_min_s: 9\n  reopen_max_s: 2\n", "reopen_min_s (9.0) must not exceed"),
    # found by an audit: every warning a second late, and new hazards 30 s apart announced as "stop"
    "a block a second long": ("audio:\n  sample_rate_hz: 8000\n  block_frames: 8192\n",
                              "block_frames (8192) at sample_rate_hz (8000) is 1024.0 ms a block, and every warning may start that late: at most 200.0 ms"),
    "a block near the stall limit": ("audio:\n  block_frames: 4096\n  stall_after_s: 0.1\n", "is 92.9 ms a block, and every warning may start that late: at most 50.0 ms"),
    "a cooldown that joins hazards": ("audio:\n  cooldown_s: 60\n", "audio.cooldown_s: 60 is not allowed: Input should be less than or equal to 10"),
    # found by a helper: each of these passed the check, and sounded 89% of the time, or a tick on every loop step
    "hazard repeat too short": ("audio:\n  hazard_repeat_s: 0.3\n", "hazard_repeat_s"),
    "hazard repeat too long": ("audio:\n  hazard_repeat_s: 30\n", "hazard_repeat_s"),
    "alive tick a buzz": ("audio:\n  alive_tick_s: 0.01\n", "alive_tick_s (0.01) must be 0 (off) or at least 2"),
    "settle before urgent": ("audio:\n  settle_after_s: 5\n", "settle_after_s (5.0) must be 0 (never) or at least urgent_after_s"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_configs_name_the_key_and_line(case, tmp_path):
    text, expected = MALFORMED[case]
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.problems, case
    joined = "\n".join(err.value.problems)
    assert expected in joined
    for line in err.value.problems:
        assert line.startswith(str(path)), line
        assert "\n" not in line and "Traceback" not in line


def test_error_names_the_yaml_line(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("camera:\n  fps: 3\naudio:\n  volume: 7\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.problems == [
        f"{path}:4: audio.volume: 7 is not allowed: Input should be less than or equal to 1 "
        "(master volume, 0.2 to 1 (full scale); lower is refused, as the fault sound must stay audible)"
    ]


def test_binary_garbage_and_missing_files(tmp_path):
    garbage = tmp_path / "garbage.yaml"
    garbage.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ConfigError, match="not a text file"):
        load_config(garbage)
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="is a folder"):
        load_config(tmp_path)


def _cli(*args, stdin=None, timeout=60, cwd=None):
    return subprocess.run([sys.executable, "-m", "walkaid", *args], input=stdin, capture_output=True, text=True, timeout=timeout,
                          cwd=cwd)


def test_config_cli_default_pipes_into_check():
    default = _cli("config", "default")
    assert default.returncode == 0
    checked = _cli("config", "check", "-", stdin=default.stdout)
    assert checked.returncode == 0, checked.stderr
    assert "OK" in checked.stdout


@pytest.mark.parametrize("case", ["unknown key", "negative rate", "list instead of mapping", "invalid yaml"])
def test_config_check_cli_bad_input_is_one_line_exit_2(case, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(MALFORMED[case][0])
    result = _cli("config", "check", str(path))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert MALFORMED[case][1] in lines[0]


def test_config_check_cli_missing_file_exit_2(tmp_path):
    result = _cli("config", "check", str(tmp_path / "nope.yaml"))
    assert result.returncode == 2 and "no such config file" in result.stderr


def test_existing_cameras_files_and_urls_are_accepted(tmp_path):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"")
    walk = _walk_folder(tmp_path / "walk")
    for device in ("0", "2", str(video), str(walk), "/dev/null", "rtsp://camera.local/stream"):
        assert parse_config(f"camera:\n  device: {device}\n").camera.device in (device, int(device) if device.isdigit() else None)


def _alias_bomb(levels=9, width=9):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return "\n".join(lines) + "\n"


def test_an_alias_bomb_is_refused_at_once(tmp_path):
    """9 levels of 9 aliases would expand to 9**9 nodes: refused before anything expands."""
    path = tmp_path / "bomb.yaml"
    path.write_text(_alias_bomb())
    result = _cli("config", "check", str(path), timeout=20)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "YAML aliases (*a0)" in lines[0] and f"{path}:2:" in lines[0]


def test_a_huge_file_is_refused_by_its_size(tmp_path):
    path = tmp_path / "huge.yaml"
    with open(path, "w") as f:
        f.write("junk:\n")
        for _ in range(200_000):
            f.write("  - 123456789012345678901234567890\n")
    with pytest.raises(ConfigError, match="a walkaid config is at most 262144 bytes"):
        load_config(path)
    result = _cli("config", "check", "-", stdin=path.read_text(), timeout=20)
    assert result.returncode == 2 and "at most 262144 bytes" in result.stderr


def test_config_check_refuses_a_camera_that_does_not_exist(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("camera:\n  device: fast\n")
    result = _cli("config", "check", str(path))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "camera.device: 'fast': no such file, folder or device" in result.stderr


def test_run_camera_takes_the_place_of_a_config_camera_that_does_not_exist(tmp_path):
    """Found by a walk-through: `walkaid run --camera` "overrides camera.device", yet a config naming a camera that
    was gone was refused before the override (while --model did override a missing model.path)."""
    from walkaid.config import ConfigError

    path = tmp_path / "c.yaml"
    path.write_text("camera:\n  device: nosuch.mp4\n  fps: 15\n")
    with pytest.raises(ConfigError, match="nosuch.mp4"):
        load_config(path)
    config = load_config(path, camera_device=str(tmp_path))
    assert config.camera.device == str(tmp_path) and config.camera.fps == 15  # the rest of the file still holds
    with pytest.raises(ConfigError, match="camera.fps"):  # and is still checked
        (tmp_path / "d.yaml").write_text("camera:\n  device: nosuch.mp4\n  fps: -1\n")
        load_config(tmp_path / "d.yaml", camera_device=str(tmp_path))
    assert load_config(None, camera_device=2).camera.device == 2


def test_config_check_refuses_a_model_that_is_not_there(tmp_path):
    """`walkaid run` would refuse it; the caregiver hears it from the check first."""
    path = tmp_path / "c.yaml"
    path.write_text(f"model:\n  path: {tmp_path / 'nope.pt'}\n")
    result = _cli("config", "check", str(path))
    assert result.returncode == 2 and "model.path" in result.stderr and "no such model file" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("setting, message", [
    ("model:\n  path: FOLDER\n", "model.path FOLDER: a folder, not a model file"),
    ("model:\n  path: NOTES\n", "model.path NOTES: not a readable model file"),  # OK until session 29; run refused it
    ("model:\n  path: ''\n", "model.path: '' is not allowed"),
    ("logging:\n  event_log: /proc/walkaid/e.jsonl\n", "logging.event_log /proc/walkaid: the system refuses new files"),
    ("audio:\n  backend: recording\n  recording_path: /proc/walkaid/r.wav\n",
     "audio.recording_path /proc/walkaid: the system refuses new files"),
    ("audio:\n  backend: recording\n  recording_path: NOTES\n", "audio.recording_path NOTES: already exists"),
])
def test_config_check_refuses_what_run_would_refuse(tmp_path, setting, message):
    (tmp_path / "notes.txt").write_text("not a model")
    places = {"FOLDER": str(tmp_path), "NOTES": str(tmp_path / "notes.txt")}
    for key, value in places.items():
        setting, message = setting.replace(key, value), message.replace(key, value)
    path = tmp_path / "c.yaml"
    path.write_text(setting)
    result = _cli("config", "check", str(path))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert message in result.stderr


def test_config_check_ignores_a_recording_path_no_backend_writes(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("audio:\n  backend: auto\n  recording_path: /proc/walkaid/r.wav\n")
    result = _cli("config", "check", str(path))
    assert result.returncode == 0, result.stderr


def test_config_check_reads_the_model_files_metadata_without_torch(tmp_path, tiny_model):
    """Quick enough to run on every edit of the config (importing torch takes seconds)."""
    path = tmp_path / "c.yaml"
    path.write_text(f"model:\n  path: {tiny_model}\n")
    code = f"import sys; from walkaid.cli import main; print(main(['config', 'check', {str(path)!r}]), 'torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.strip().splitlines()[-1] == "0 False", (result.stdout, result.stderr)


def test_config_check_refuses_a_single_image_as_the_camera(tmp_path):
    (tmp_path / "frame.png").write_bytes(b"\x89PNG")
    path = tmp_path / "c.yaml"
    path.write_text(f"camera:\n  device: {tmp_path / 'frame.png'}\n")
    result = _cli("config", "check", str(path))
    assert result.returncode == 2 and "a single image; a folder of images plays as a camera" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def _walk_folder(folder):
    folder.mkdir()
    (folder / "walk.yaml").write_text("format: walkaid-walk/1\n")
    return folder


@pytest.mark.parametrize("case", ["empty folder", "folder of walks", "folder of other files"])
def test_config_check_refuses_the_camera_folders_walkaid_run_refuses(tmp_path, case):
    """config check and `walkaid run` give one answer (walkaid.runtime.inputs): it accepted any folder."""
    from walkaid.errors import UserError
    from walkaid.runtime.inputs import input_kind

    device = tmp_path / "camera"
    device.mkdir()
    if case == "folder of walks":
        _walk_folder(device / "w1"), _walk_folder(device / "w2")
    elif case == "folder of other files":
        (device / "notes.txt").write_text("x")
    with pytest.raises(UserError) as refused:
        input_kind(str(device))
    with pytest.raises(ConfigError) as checked:
        parse_config(f"camera:\n  device: {device}\n")
    assert str(refused.value).split(": ", 1)[1] in str(checked.value)



def test_a_training_config_is_named_as_one_not_listed_key_by_key(tmp_path):
    preset = _cli("train", "--print-preset", "tiny")
    path = tmp_path / "tiny.yaml"
    path.write_text(preset.stdout)
    result = _cli("config", "check", str(path))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "a training config (for `walkaid train --config`), not a walkaid config" in result.stderr


def test_a_late_urgent_sound_needs_no_settle_after_s_of_its_own():
    """Found by a reviewer: urgent_after_s 40 (allowed up to 120) was refused for the default settle_after_s 30,
    a key the caregiver never set; the settle waits for the urgent sound instead."""
    config = parse_config("audio:\n  escalate_after_s: 10\n  urgent_after_s: 40\n")
    assert config.audio.urgent_after_s == 40 and config.audio.settle_after_s == 30


# Found by a helper: a caregiver fixing a config one `config check` at a time. A bad key hid the checks that need
# the file's other keys (the camera, the sounds folder, the model file), and a section's first contradiction hid its next.
EVERY_PROBLEM = """\
camera:
  fps: -1
  device: fast
  reconnect_min_s: 9
  reconnect_max_s: 2
hysteresis:
  t_enter: 0.8
  t_exit: 0.6
audio:
  reopen_min_s: 9
  reopen_max_s: 2
  escalate_after_s: 10
  urgent_after_s: 5
  sounds_dir: /nonexistent-sounds
model:
  path: /nonexistent-model.pt
"""


def test_every_problem_is_listed_in_one_run(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(EVERY_PROBLEM)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    problems = err.value.problems
    expected = [":2: camera.fps: -1 is not allowed", ":3: camera.device: 'fast': no such file",
                ":7: hysteresis: t_enter (0.8) must be below t_exit (0.6)",  # at the key each names first
                ":10: audio: reopen_min_s (9.0) must not exceed reopen_max_s (2.0)",
                ":13: audio: urgent_after_s (5.0) must not be below escalate_after_s (10.0)",
                ":14: audio.sounds_dir: '/nonexistent-sounds': no such folder"]
    assert len(problems) == len(expected), problems
    for want in expected:
        assert sum(want in p for p in problems) == 1, (want, problems)
    for line in problems:
        assert line.startswith(f"{path}:") and "\n" not in line
    # camera's own keys failed, so whether they agree with each other is not known yet, and is not guessed
    assert not any("reconnect_min_s" in p for p in problems)
    assert err.value.notes == [f"{path}:1: camera: whether its keys agree with each other is checked once its errors above are fixed"]


def test_config_check_lists_every_problem_one_line_each_exit_2(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(EVERY_PROBLEM)
    result = _cli("config", "check", str(path))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("walkaid: config error: ")]
    notes = [line for line in lines if line.startswith("walkaid: note: ")]
    assert len(errors) + len(notes) == len(lines) and len(notes) == 1 and "camera:" in notes[0]
    assert len(errors) == 7, lines  # the six of load_config, and the model file
    assert "model.path /nonexistent-model.pt: no such model file" in errors[-1] and f"{path}:16:" in errors[-1]


def test_a_section_with_good_keys_is_checked_across_them_beside_another_sections_bad_key(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("rate:\n  inference_hz: -3\naudio:\n  settle_after_s: 5\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert len(err.value.problems) == 2 and "rate.inference_hz: -3" in err.value.problems[0]
    assert f"{path}:4: audio: settle_after_s (5.0) must be 0 (never) or at least urgent_after_s (8.0)" == err.value.problems[1]
    assert err.value.notes == []


def test_config_check_prints_its_problems_in_the_files_order(tmp_path):
    """Found by a review: the model file's problem was added after the others were sorted, so line 1's
    printed after line 3's."""
    path = tmp_path / "c.yaml"
    path.write_text("model:\n  path: /nonexistent-model.pt\nrate:\n  inference_hz: -3\n")
    result = _cli("config", "check", str(path))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 2 and f"{path}:2: model.path" in lines[0] and f"{path}:4: rate.inference_hz" in lines[1], lines


def test_a_section_with_every_key_commented_out_is_the_sections_defaults(tmp_path):
    """Found by a probe: `hysteresis:` alone (its keys of `config default` commented out) was refused,
    and a section given a number named a Python class."""
    path = tmp_path / "c.yaml"
    path.write_text("hysteresis:\n#  sensitivity: quiet\naudio:\n  volume: 0.5\n")
    assert load_config(path).hysteresis == WalkaidConfig().hysteresis
    path.write_text("camera: 5\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.problems == [f"{path}:1: camera: 5 is not allowed: a section holds keys, each on its own indented "
                                  "line below its name (or leave the section out)"]


def test_a_key_given_twice_is_listed_beside_the_other_problems(tmp_path):
    """Found by a probe: one duplicate key hid every other problem of the file."""
    path = tmp_path / "c.yaml"
    path.write_text("camera:\n  fps: 1\ncamera:\n  fps: 2\naudio:\n  volume: 7\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert len(err.value.problems) == 2, err.value.problems
    assert err.value.problems[0] == f"{path}:3: camera: duplicate key (first given at line 1); give each section once: put its keys together under one, or replace the old section with the one pasted in"
    assert err.value.problems[1].startswith(f"{path}:6: audio.volume: 7 is not allowed")


def test_a_file_of_another_kind_is_one_line_not_a_line_per_key(tmp_path):
    """Found by a developer walk-through: a walk's walk.yaml given as --config gave 11 to 15 lines of unknown keys."""
    walk_yaml = tmp_path / "walk.yaml"
    walk_yaml.write_text("format: walkaid-walk/1\nfps: 3.0\nwidth_px: 256\nlayout: mono\ncamera:\n  model: equidistant\n")
    with pytest.raises(ConfigError) as err:
        load_config(walk_yaml)
    assert err.value.problems == [f"{walk_yaml}: a recorded walk's walk.yaml (walkaid-walk/1), not a walkaid config; "
                                  "`walkaid config default` writes one"]
    other = tmp_path / "other.yaml"
    other.write_text("name: x\nepochs: 3\n")
    with pytest.raises(ConfigError) as err:
        load_config(other)
    assert len(err.value.problems) == 1 and "none of its keys (name, epochs) is a section of a walkaid config (allowed: camera, " \
        in err.value.problems[0], err.value.problems
    other.write_text("preset: cpu\ngan:\n  epochs: 2\n")  # a training config without `model:` (found by a review)
    with pytest.raises(ConfigError) as err:
        load_config(other)
    assert err.value.problems == [f"{other}: a training config (for `walkaid train --config`), not a walkaid config; "
                                  "`walkaid config default` writes one"]
    other.write_text("name: x\nepochs: 3\n")
    with pytest.raises(ConfigError) as err:  # --camera adds a camera section: the file's own keys still decide
        load_config(other, camera_device=0)
    assert len(err.value.problems) == 1 and "none of its keys (name, epochs)" in err.value.problems[0]
    assert load_config(None).camera == WalkaidConfig().camera  # and one unknown key beside known ones is still named as before
    other.write_text("camera:\n  fps: 3\nextra: 1\n")
    with pytest.raises(ConfigError, match="extra: unknown key"):
        load_config(other)


def test_the_value_a_key_given_twice_replaced_is_checked_too_at_its_own_line(tmp_path):
    """Found by the caregiver walk-through: `t_enter: 5` then `t_enter: 0.4` said only "duplicate key";
    deleting the later line, as a caregiver might, then met the range error in a second round."""
    path = tmp_path / "c.yaml"
    path.write_text("hysteresis:\n  t_enter: 5\n  t_enter: 0.4\n  t_enter: 0.3\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.problems == [
        f"{path}:2: hysteresis.t_enter: 5 is not allowed: Input should be less than 1 "
        f"({HysteresisConfig.model_fields['t_enter'].description}) "
        "(line 3 gives the key again)",
        f"{path}:3: hysteresis.t_enter: duplicate key (first given at line 2); give each key once",
        f"{path}:4: hysteresis.t_enter: duplicate key (first given at line 2); give each key once"]
    path.write_text("hysteresis:\n  t_enter: 0.9\n  t_enter: 0.4\n")  # valid alone, not beside t_exit (found by a review)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.problems[0].startswith(f"{path}:2: hysteresis: t_enter (0.9) must be below t_exit")
    path.write_text("hysteresis:\n  t_enter: 0.4\n  t_enter: 0.3\n")  # a valid value replaced: only the duplicate
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.problems == [f"{path}:3: hysteresis.t_enter: duplicate key (first given at line 2); give each key once"]


def test_a_section_given_twice_is_checked_at_the_lines_of_the_one_that_counts(tmp_path):
    """Found by a review: the first copy's lines were given for the second copy's values (YAML keeps the later)."""
    path = tmp_path / "c.yaml"
    path.write_text("camera:\n  fps: -1\ncamera:\n  fps: 99999\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.problems[0].startswith(f"{path}:3: camera: duplicate key")
    assert err.value.problems[1].startswith(f"{path}:4: camera.fps: 99999 is not allowed"), err.value.problems


def test_a_problem_between_keys_points_at_the_key_the_file_gives(tmp_path):
    """Found by a review: with only t_exit in the file, t_enter's (the preset's) problem pointed at the header."""
    path = tmp_path / "c.yaml"
    path.write_text("hysteresis:\n  sensitivity: standard\n  t_exit: 0.3\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    # the value the caregiver did not write is named as the preset's (found in session 37's notes: as if set)
    assert err.value.problems == [f"{path}:3: hysteresis: t_enter (0.45 from sensitivity: standard) must be below t_exit (0.3)"]


def test_a_relative_output_path_is_beside_the_config_never_the_working_folder(tmp_path, monkeypatch):
    """Found by a README walk-through: model.path and sounds_dir were found beside the config, while
    recording_path and event_log went wherever the command was typed."""
    home = tmp_path / "home"
    home.mkdir()
    (home / "home.yaml").write_text("audio:\n  recording_path: out/run.wav\nlogging:\n  event_log: events.jsonl\n")
    (home / "auto.yaml").write_text("logging:\n  event_log: auto\n")
    (home / "absolute.yaml").write_text(f"logging:\n  event_log: {tmp_path / 'elsewhere.jsonl'}\n")
    monkeypatch.chdir(tmp_path)
    config = load_config(home / "home.yaml")
    assert config.audio.recording_path == str(home / "out" / "run.wav")
    assert config.logging.event_log == str(home / "events.jsonl")
    assert load_config(home / "auto.yaml").logging.event_log == "auto"
    assert load_config(home / "absolute.yaml").logging.event_log == str(tmp_path / "elsewhere.jsonl")
    assert load_config(None).logging.event_log == "auto"


def test_a_relative_model_path_is_looked_for_beside_the_config_first(tmp_path, tiny_model, monkeypatch):
    """Found by a caregiver's walk-through: home.yaml beside models/home.fp32.pt passed `config check` in its own
    folder and failed from any other ("no such model file"), which the wearer's `walkaid run` would meet."""
    home = tmp_path / "home"
    (home / "models").mkdir(parents=True)
    shutil.copy(tiny_model, home / "models" / "home.fp32.pt")
    (home / "sounds").mkdir()
    (home / "home.yaml").write_text("model:\n  path: models/home.fp32.pt\naudio:\n  sounds_dir: sounds\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    config = load_config(home / "home.yaml")
    assert config.model.path == str(home / "models" / "home.fp32.pt") and config.audio.sounds_dir == str(home / "sounds")
    assert load_config(None).model.path == "models/gonet-t.fp32.pt"  # the default still finds the shipped model
    (home / "other.yaml").write_text("model:\n  path: models/nope.pt\n")
    result = _cli("config", "check", str(home / "other.yaml"), cwd=elsewhere)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert f"model.path models/nope.pt: no such model file (looked for beside {home / 'other.yaml'}, in {elsewhere} and " \
           "among the shipped models)" in result.stderr
    # a review: a link to the config looks beside its target; an absolute path names no places it was not looked for
    (elsewhere / "walkaid.yaml").symlink_to(home / "home.yaml")
    assert load_config(elsewhere / "walkaid.yaml").model.path == str(home / "models" / "home.fp32.pt")
    (home / "abs.yaml").write_text(f"model:\n  path: {home / 'nope.pt'}\n")
    result = _cli("config", "check", str(home / "abs.yaml"), cwd=elsewhere)
    assert f"model.path {home / 'nope.pt'}: no such model file (make one" in result.stderr, result.stderr


@pytest.mark.parametrize("text", [
    "audio:\n  alive_tick_s: 2\n",  # the documented "2 or more"
    "audio:\n  alive_tick_s: 0\n",  # off
    "hysteresis:\n  t_enter: 0.5\n  t_exit: 0.55\n",  # a narrow band is a band
    "audio:\n  escalate_after_s: 20\n  urgent_after_s: 20\n  settle_after_s: 20\n",  # the bounds themselves
    "audio:\n  settle_after_s: 0\n",  # never
    "audio:\n  reopen_min_s: 2\n  reopen_max_s: 2\n",
    "camera:\n  reconnect_min_s: 2\n  reconnect_max_s: 2\n",
])
def test_the_edges_of_each_cross_field_rule_load(text):
    """Found by an audit: the tests only checked refusals, so a rule tightened past its documented edge passed."""
    parse_config(text)


def test_a_value_is_named_as_the_yaml_wrote_it(tmp_path, capsys):
    """Found by a caregiver's walk-through: `sensitivity: null` was 'None is not allowed', and `t_enter: 0,3`
    (a comma-decimal locale) got no word on the comma."""
    from walkaid.cli import main

    path = tmp_path / "c.yaml"
    path.write_text("hysteresis:\n  t_enter: 0,3\n  sensitivity: null\n")
    assert main(["config", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "hysteresis.t_enter: '0,3' is not allowed: Input should be a valid number (a decimal point, not a comma: 0.3)" in err
    assert "hysteresis.sensitivity: null is not allowed" in err and "None" not in err
