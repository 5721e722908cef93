"""The benchmark family: one command in ``walkaid --help``, one output shape, bad input refused before measuring."""

import json
import logging

import pytest

from walkaid.cli import build_parser, main


def _subcommands(parser):
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return action.choices


def test_help_lists_one_benchmark_family_and_no_benchmark_flags_elsewhere(capsys):
    commands = _subcommands(build_parser())
    assert [name for name in commands if "bench" in name] == ["bench"]
    assert set(_subcommands(commands["bench"])) == {"model", "live", "soak", "preprocess", "simulate"}
    for name, parser in commands.items():
        if name == "bench":
            continue
        options = {o for a in parser._actions for o in a.option_strings}
        assert not {o for o in options if "bench" in o or o in ("--soak", "--measure-pan")}, name
    assert not [name for name in _subcommands(commands["dataset"]) if "bench" in name]


def test_preprocess_report_has_the_common_envelope(capsys):
    assert main(["bench", "preprocess", "--width", "64", "--height", "32", "--size", "32", "--frames", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["bench"] == "preprocess" and report["format"] == "walkaid-bench/1"
    assert report["settings"] == {"width_px": 64, "height_px": 32, "size_px": 32, "lens": "dual-left", "layout": "mono",
                                  "view": "the whole lens", "model": None, "frames": 2}
    assert set(report["results"]) == {"setup_ms", "median_ms", "p95_ms"}
    assert report["machine"]["logical_cpus"] >= 1


def test_preprocess_times_what_a_model_file_reads(tmp_path, capsys):
    """Found by a helper: bench preprocess timed the whole lens at 128 px, while the shipped model reads a
    70-degree view at 64 px (its file says so)."""
    from walkaid.export.frames import generated_frames
    from walkaid.export.script import export_model
    from walkaid.export.untrained import untrained_nets

    nets = untrained_nets(image_size=32, width=8, seed=0)
    model = tmp_path / "view.fp32.pt"
    export_model(nets, model, generated_frames(nets["gen"], calibration=2, verification=2), precision="fp32",
                 meta={"untrained": True, "preprocessing": {"view": {"fov_deg": 70.0, "pitch_deg": 20.0}}})
    assert main(["bench", "preprocess", "--model", str(model), "--width", "64", "--height", "32", "--frames", "2", "--json"]) == 0
    settings = json.loads(capsys.readouterr().out)["settings"]
    assert (settings["size_px"], settings["layout"], settings["view"]) == (32, "mono", "a 70° view pitched 20° down")
    assert main(["bench", "preprocess", "--model", str(model), "--size", "64"]) == 2
    assert "--size: --model" in capsys.readouterr().err


def test_simulate_table_and_json_file_carry_the_same_figures(tmp_path, capsys):
    out = tmp_path / "sim.json"
    assert main(["bench", "simulate", "--size", "32", "--frames", "2", "--json", str(out)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("walkaid bench simulate: 32x32 mono:") and table[1].startswith("walkaid bench simulate: 32x32 mono+depth:")
    report = json.loads(out.read_text())
    assert report["bench"] == "simulate" and report["settings"] == {"size_px": 32, "frames": 2, "seed": 1}
    assert report["results"]["mono"]["frames"] == 2 and report["results"]["mono+depth"]["depth"] is True
    assert f"{report['results']['mono']['fps_cpu']:.1f} frames/s" in table[0]


SOAK_RANGE = ("--minutes must be at least 0.2 (its two sound stalls and the faults they raise need 12 s) and at most "
              "10080 (a week)")


@pytest.mark.parametrize("argv, message", [
    (["bench", "simulate", "--size", "33"], "--size must be an even number of pixels from 32 to 1024, got 33"),
    (["bench", "simulate", "--frames", "0"], "--frames must be 1 to 1,000,000, got 0"),
    (["bench", "preprocess", "--frames", "0"], "--frames must be 1 to 1,000,000, got 0"),
    (["bench", "preprocess", "--frames", "100000000000"], "--frames must be 1 to 1,000,000, got 100000000000"),
    (["bench", "model", "x.pt", "--threads", "0"], "--threads must be 1 to 64, got 0"),  # as above it (a walk-through)
    (["bench", "preprocess", "--width", "1", "--height", "1"], "--width must be 16 to 8,192 px, got 1"),  # not the circle's centre
    (["bench", "model", "x.pt", "--threads", "100000"], "--threads must be 1 to 64, got 100000"),
    (["bench", "model", "x.pt", "--frames", "100000000000"], "--frames must be 1 to 1,000,000, got 100000000000"),  # ran for days
    (["bench", "live", "--seconds", "0"], "--seconds must be more than 0 and at most 86400 (a day), got 0"),
    (["bench", "live", "--seconds", "1e9"], "--seconds must be more than 0 and at most 86400 (a day), got 1e+09"),
    (["bench", "soak", "--minutes", "-1"], f"{SOAK_RANGE}, got -1"),
    (["bench", "soak", "--minutes", "1e9"], f"{SOAK_RANGE}, got 1e+09"),  # a thread crashed
    (["bench", "soak", "--minutes", "0.00001"], f"{SOAK_RANGE}, got 1e-05"),  # it measured, then a traceback (an audit)
])
def test_bad_arguments_are_one_line_and_exit_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"walkaid: error: {message}"]


@pytest.mark.parametrize("argv", [["bench", "soak", "--minutes", "inf"], ["bench", "live", "--seconds", "nan"]])
def test_a_number_that_is_not_finite_is_refused_by_the_parser(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"walkaid: error: argument {argv[2]}: must be a finite number, got {argv[3]!r} (`walkaid bench {argv[1]} --help` lists the options)"]


def test_soak_refuses_a_bad_model_before_the_sound_output_opens(tmp_path, capsys, caplog):
    (tmp_path / "bad.pt").write_text("not a model")
    caplog.set_level(logging.INFO)
    assert main(["bench", "soak", "--model", str(tmp_path / "bad.pt"), "--minutes", "0.2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"walkaid: error: {tmp_path / 'bad.pt'}: not a readable model file"), err
    assert not [r for r in caplog.records if r.name.startswith("walkaid.runtime")], caplog.text  # "sound output: ..." came first


def test_an_existing_json_file_is_refused_before_measuring(tmp_path, capsys):
    out = tmp_path / "earlier.json"
    out.write_text("an earlier run")
    assert main(["bench", "preprocess", "--frames", "1", "--json", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert out.read_text() == "an earlier run"
    assert main(["bench", "preprocess", "--frames", "1", "--json", str(tmp_path / "a" / "new.json")]) == 0
    assert json.loads((tmp_path / "a" / "new.json").read_text())["bench"] == "preprocess"  # its folder is made
    capsys.readouterr()
    # found by an audit: a trailing slash was refused only after the whole benchmark had run
    assert main(["bench", "soak", "--minutes", "0.2", "--json", f"{tmp_path / 'soak.json'}/"]) == 2
    assert "ends in '/', a folder's name" in capsys.readouterr().err
