"""The command line: what `walkaid --help` offers, and how it answers bad input."""

import argparse
import importlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from walkaid.cli import COMMAND_MODULES, build_parser, main


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "walkaid", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def help_commands() -> set[str]:
    """The command names `walkaid --help` lists (one indented name per command)."""
    result = _cli("--help")
    assert result.returncode == 0 and not result.stderr
    return set(re.findall(r"^ {4}([a-z][a-z-]*)\b", result.stdout, flags=re.MULTILINE))


def _commands_of(module_name: str) -> set[str]:
    """The commands one area adds, registered on a parser of their own."""
    subparsers = argparse.ArgumentParser().add_subparsers()
    importlib.import_module(module_name).register(subparsers)
    return set(subparsers.choices)


@pytest.mark.parametrize("name", COMMAND_MODULES)
def test_every_command_area_adds_commands_that_help_lists(name, help_commands):
    commands = _commands_of(name)
    assert commands and commands <= help_commands, (commands, help_commands)


def test_help_lists_the_commands(help_commands):
    assert {"run", "replay", "demo", "tune", "simulate", "annotate", "dataset", "train", "export", "evaluate",
            "config", "model"} <= help_commands


def test_every_command_has_its_own_help(capsys):
    subparsers = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for command in subparsers.choices:
        with pytest.raises(SystemExit) as exit_:
            main([command, "--help"])
        assert exit_.value.code == 0, command
        assert capsys.readouterr().out.startswith(f"usage: walkaid {command}"), command


@pytest.mark.parametrize("args, named, help_of", [
    (["run", "--no-such-flag"], "--no-such-flag", "walkaid run"),  # not the top level's usage (found by a helper)
    (["--no-such-flag", "run"], "--no-such-flag", "walkaid"),  # but an option before the command is the top level's
    (["dataset", "build", "--walks", "w", "--out", "o", "--size", "many"], "--size", "walkaid dataset build"),
    (["simulate", "--out", "x", "--seconds", "abc"], "--seconds", "walkaid simulate"),
    (["replay"], "--out", "walkaid replay"),
    (["dataset"], "SUBCOMMAND", "walkaid dataset"),  # as config, model and bench: an area without its action is an error
])
def test_a_bad_flag_exits_2_with_one_line_naming_it_and_where_the_options_are(args, named, help_of):
    """One line, not argparse's usage block before it (nine lines for simulate)."""
    result = _cli(*args)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert lines[0].startswith("walkaid: error:") and named in lines[0] and f"`{help_of} --help`" in lines[0]


def test_model_info_json_counts_the_real_module():
    result = _cli("model", "info", "--arch", "gonet-t", "--size", "32", "--width", "8", "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["params"] > 0 and info["macs"] > 0
    wider = json.loads(_cli("model", "info", "--arch", "gonet-t", "--size", "32", "--width", "16", "--json").stdout)
    assert wider["params"] > info["params"] and wider["macs"] > info["macs"]


def test_model_info_of_a_file_says_what_the_file_records_and_counts_its_network(tiny_model, tmp_path, capsys):
    """Found by a walk-through: `walkaid model info` described the paper's 128 px network, whatever was shipped, and
    took no model file, so a caregiver could not tell which model (or which adaptation) a file holds."""
    from walkaid.modelfile import read_metadata

    meta = read_metadata(tiny_model)
    assert main(["model", "info", str(tiny_model)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f"{tiny_model}: {meta['precision']}") and "UNTRAINED" in printed
    assert f"at {meta['image_size']} px, {meta['channels']} channels, width {meta['config']['width']}" in printed
    assert main(["model", "info", str(tiny_model), "--json"]) == 0
    counted = json.loads(capsys.readouterr().out)
    assert counted["file"]["weights_sha256"] == meta["weights_sha256"] and counted["params"] > 0
    assert main(["model", "info", str(tiny_model), "--size", "64"]) == 2  # the file's network is its own
    assert "--size cannot be given with it" in capsys.readouterr().err
    (tmp_path / "notes.pt").write_text("not a model")
    assert main(["model", "info", str(tmp_path / "notes.pt")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.parametrize("args", [["--size", "33"], ["--features", "R+X"], ["--arch", "resnet"],
                                  ["--size", "100000"], ["--width", "100000"], ["--channels", "5"]])  # MemoryError, or accepted
def test_model_info_bad_values_exit_2(args):
    result = _cli("model", "info", *args)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith("walkaid: error:")


def test_a_network_size_names_both_rules_at_once(capsys):
    """Found by an audit: --size 33 passed the "32 to 512" check, then failed deeper on a multiple of 16,
    a rule neither the help nor the first line named."""
    from walkaid.errors import UserError
    from walkaid.train.config import check_network_size

    for size in (33, 600):
        with pytest.raises(UserError, match="^--size must be") as raised:
            check_network_size(size, 8)
        assert "multiple of 16" in str(raised.value) and "32 to 512" in str(raised.value)
    check_network_size(48, 8)


def test_unknown_command_exits_2(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["fly"])
    assert exit_.value.code == 2


def test_a_config_with_two_problems_prints_two_error_lines(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("hysteresis:\n  no_such_key: 1\nrate:\n  nor_this: 2\n")
    assert main(["evaluate", "warnings", "--seeds", "9001", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("walkaid: error: ") for line in err)
    assert any("no_such_key" in line for line in err) and any("nor_this" in line for line in err)



def test_a_name_that_is_not_utf8_is_one_line_not_a_crash(tmp_path, capsys):
    """OpenCV crashes (a segfault) on such a path: refused before anything opens it."""
    import os

    bad = os.fsdecode(bytes(tmp_path) + b"/w\xff")  # how Python hands such a name over: a surrogate escape
    assert main(["replay", bad, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not valid UTF-8" in err[0] and "\\xff" in err[0]
    assert not (tmp_path / "r").exists()


def test_an_image_folder_with_a_name_that_is_not_utf8_is_refused_with_one_line(tmp_path):
    import os

    import cv2
    import numpy as np

    from walkaid.errors import UserError
    from walkaid.runtime.inputs import image_frames

    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), np.zeros((8, 8, 3), np.uint8))
    with open(os.path.join(os.fsencode(folder), b"b\xff.png"), "wb") as f:
        f.write((folder / "a.png").read_bytes())
    with pytest.raises(UserError, match="is not valid UTF-8"):
        list(image_frames(folder))


def test_a_broken_video_is_one_line_without_opencvs_own_log_lines(tmp_path):
    """FFmpeg used to print "moov atom not found" before walkaid's line about the same file."""
    (tmp_path / "empty.mp4").write_bytes(b"")
    done = subprocess.run([sys.executable, "-m", "walkaid", "replay", str(tmp_path / "empty.mp4"), "--out", str(tmp_path / "r")],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path,
                          env={k: v for k, v in __import__("os").environ.items() if not k.startswith("OPENCV_")})
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [f"walkaid: error: {tmp_path / 'empty.mp4'}: cannot open the video "
                                                "(truncated, or not a video OpenCV can read)"]


def test_a_path_the_system_refuses_is_one_line_not_a_traceback(capsys, monkeypatch):
    """/proc, /sys, a read-only share or a full disk: what no check can foresee still ends in one line."""
    import walkaid.config

    def refused():
        raise PermissionError(1, "Operation not permitted", "/sys/rx")

    monkeypatch.setattr(walkaid.config, "default_config_text", refused)
    assert main(["config", "default"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == ["walkaid: error: /sys/rx: Operation not permitted (-v shows where)"]
    with pytest.raises(PermissionError):  # -v: the traceback, for the developer
        main(["-v", "config", "default"])


def test_a_model_file_torch_cannot_write_is_one_line_not_a_traceback(tmp_path, capsys, monkeypatch):
    """Found by an audit: on a full disk `walkaid adapt` ended in torch's RuntimeError traceback, exit 1."""
    import torch

    def full_disk(*args, **kwargs):
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 576 vs 534")  # measured, tmpfs

    monkeypatch.setattr(torch.jit, "save", full_disk)
    assert main(["export", "--untrained", "--fp32", "--out", str(tmp_path / "m.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "could not be written (a full disk?): [enforce fail at inline_container.cc:672]" in err[0]
    assert not list(tmp_path.iterdir())  # nothing half-written left
    monkeypatch.setattr(torch.jit, "save", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("another bug")))
    with pytest.raises(RuntimeError, match="another bug"):  # any other RuntimeError is a defect: its traceback
        main(["export", "--untrained", "--fp32", "--out", str(tmp_path / "m.pt")])


def _all_actions(parser):
    """Every option of every command and subcommand, with the command's name."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _all_actions(sub)
        else:
            yield parser.prog, action


def _all_parsers(parser):
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _all_parsers(sub)


def test_options_that_exclude_each_other_have_no_default_a_user_could_type():
    """argparse takes a value equal to the default as not given: "tune --max-missed 0 --max-false-alarms 1" passed."""
    flags = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._StoreConstAction)
    groups = [g for p in _all_parsers(build_parser()) for g in p._mutually_exclusive_groups]
    assert len(groups) >= 2
    typed = [a.option_strings for g in groups for a in g._group_actions if not isinstance(a, flags) and a.default is not None]
    assert typed == []


@pytest.mark.parametrize("argv, dest", [
    (["bench", "model", "models/gonet-t.fp32.pt"], "model"),
    (["train", "all", "--data", "d", "--out", "o", "--gan-from", "models/gonet-t.ckpt"], "gan_from"),
    (["adapt", "w", "--model", "models/gonet-t.fp32.pt", "--out", "o.fp32.pt"], "model"),
    (["export", "models/gonet-t.ckpt", "--fp32", "--out", "o.pt"], "source"),
    (["export-study", "models/gonet-t.ckpt", "--calibration", "d"], "source"),
])
def test_a_shipped_file_is_found_from_any_folder_by_every_command_that_takes_one(tmp_path, monkeypatch, argv, dest):
    """Found by a helper: `run --model models/...` worked from anywhere, `bench model models/...` only in the checkout."""
    monkeypatch.chdir(tmp_path)
    shipped = next(a for a in argv if a.startswith("models/"))
    given = Path(getattr(build_parser().parse_args(argv), dest))
    assert given.is_file() and given.name == Path(shipped).name


def test_a_name_too_long_for_the_system_is_one_line(tmp_path, monkeypatch):
    """Found by a reviewer: looking for a shipped file while parsing met ENAMETOOLONG outside the one-line handler."""
    monkeypatch.chdir(tmp_path)
    result = _cli("bench", "model", "a" * 300 + ".pt")
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_every_number_option_refuses_nan_and_infinity():
    """argparse's float takes "nan" and "inf": --minutes nan reached pydantic as a traceback (evaluate real)."""
    from walkaid.errors import finite_float

    floats = [(prog, a.option_strings) for prog, a in _all_actions(build_parser()) if a.type is float]
    assert floats == []
    assert sum(a.type is finite_float for _, a in _all_actions(build_parser())) > 20
    for text in ("nan", "inf", "-inf", "NaN", "ten"):
        with pytest.raises(argparse.ArgumentTypeError):
            finite_float(text)
    assert finite_float("1e3") == 1000.0
    result = _cli("simulate", "--out", "o", "--seconds", "inf")
    assert result.returncode == 2 and result.stderr.strip().splitlines() == [
        "walkaid: error: argument --seconds: must be a finite number, got 'inf' (`walkaid simulate --help` lists the options)"]



@pytest.mark.parametrize("signum, code, line", [(signal.SIGINT, 130, "walkaid: interrupted"),
                                                (signal.SIGTERM, 143, "walkaid: interrupted (SIGTERM)")])
def test_a_signal_while_the_commands_load_is_one_line_and_its_exit_code(monkeypatch, capsys, signum, code, line):
    """Found by a helper: Ctrl-C in walkaid run's first 0.3 s printed a traceback from the imports; SIGTERM killed it silently."""
    import walkaid.cli

    def interrupted_while_importing():
        os.kill(os.getpid(), signum)
        time.sleep(5)  # the handler raises before this ends
        raise AssertionError("the signal was not delivered")

    before = signal.getsignal(signal.SIGTERM)
    # as in a terminal: a suite started in the background of a non-interactive shell inherits SIGINT ignored
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    monkeypatch.setattr(walkaid.cli, "build_parser", interrupted_while_importing)
    try:
        assert main(["run"]) == code
    finally:
        signal.signal(signal.SIGINT, previous_int)
    assert capsys.readouterr().err.strip().splitlines() == [line]
    assert signal.getsignal(signal.SIGTERM) is before  # main leaves the handler as it found it


def _entry_in_a_process(script: str) -> subprocess.CompletedProcess:
    """``script`` (which ends in walkaid.cli.entry()) in a Python of its own, with SIGINT not ignored, as in a
    terminal, whatever the shell that started the suite did."""
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_process_ends_changes_neither_its_output_nor_its_exit_code(signum):
    """Found by the wearer walk-through: Ctrl-C or SIGTERM that landed after the command had finished (the
    interpreter shutting down) killed the process by that signal, or printed a KeyboardInterrupt traceback."""
    script = (f"import atexit, os, walkaid.cli\n"
              f"walkaid.cli.main = lambda argv=None: 3  # a command that finished with its exit code\n"
              f"atexit.register(lambda: os.kill(os.getpid(), {int(signum)}))  # runs as the interpreter shuts down\n"
              f"walkaid.cli.entry()\n")
    result = _entry_in_a_process(script)
    assert (result.returncode, result.stderr) == (3, "")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_in_the_last_of_the_teardown_is_ignored_too(signum):
    """From a review: after the atexit handlers Python resets its own signal handlers to the default action, so a
    signal during module teardown (here from a __del__) killed the process by the signal."""
    script = (f"import os, time, walkaid.cli\n"
              f"class Late:\n"
              f"    def __del__(self):  # module teardown: after the atexit handlers, and after Python reset its handlers\n"
              f"        os.kill(os.getpid(), {int(signum)})\n"
              f"        time.sleep(0.3)\n"
              f"late = Late()\n"
              f"walkaid.cli.main = lambda argv=None: 3\n"
              f"walkaid.cli.entry()\n")
    result = _entry_in_a_process(script)
    assert (result.returncode, result.stderr) == (3, "")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_shutdown_that_hangs_after_the_command_finished_stays_stoppable(signum):
    """From a review: with both signals ignored once main returned, a shutdown hung joining a thread could only be
    ended by SIGKILL. The signal now ends it at once, with the command's exit code."""
    script = (f"import os, threading, time, walkaid.cli\n"
              f"def main(argv=None):\n"
              f"    def late():\n"
              f"        time.sleep(1.0)\n"
              f"        os.kill(os.getpid(), {int(signum)})  # while the interpreter waits for this thread\n"
              f"        time.sleep(60)\n"
              f"    threading.Thread(target=late).start()  # not a daemon: the shutdown joins it\n"
              f"    return 3\n"
              f"walkaid.cli.main = main\n"
              f"walkaid.cli.entry()\n")
    started = time.monotonic()
    result = _entry_in_a_process(script)
    assert (result.returncode, result.stderr) == (3, "") and time.monotonic() - started < 30
