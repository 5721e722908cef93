"""walkaid demo: simulate once (cached), replay, print the summary and where the report is."""

from __future__ import annotations

from pathlib import Path

import pytest

from walkaid.cli import main


def test_a_model_named_that_is_not_there_is_named_not_the_shipped_one(tmp_path, capsys):
    assert main(["demo", "--model", str(tmp_path / "mine.pt")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"walkaid: error: --model {tmp_path / 'mine.pt'}: no such model file (make one with `walkaid export`)"]


def test_demo_without_the_model_is_one_clear_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("WALKAID_CACHE", str(tmp_path / "cache"))
    assert main(["demo", "--model", str(tmp_path / "gonet-t.int8.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gonet-t.int8.pt" in err[0]
    assert not (tmp_path / "cache").exists()  # nothing simulated for a demo that cannot run


@pytest.mark.parametrize("argv, message", [
    (["--seconds", "0"], "--seconds must be > 0 and at most 3600"),
    (["--seconds", "1e9"], "--seconds must be > 0 and at most 3600"),
    (["--seed", "-1"], "--seed must be 0 or more"),
    (["--out", "FULL"], "already exists and is not empty"),  # said before minutes of simulation
])
def test_bad_input_is_refused_before_anything_is_simulated(tmp_path, tiny_model, capsys, monkeypatch, argv, message):
    monkeypatch.setenv("WALKAID_CACHE", str(tmp_path / "cache"))
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    argv = [str(tmp_path / "full") if a == "FULL" else a for a in argv]
    assert main(["demo", "--model", str(tiny_model), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "cache").exists() and (tmp_path / "full" / "keep.txt").read_text() == "mine"


def test_demo_simulates_once_and_reports(tmp_path, tiny_model, capsys, monkeypatch):
    monkeypatch.setenv("WALKAID_CACHE", str(tmp_path / "cache"))
    args = ["demo", "--model", str(tiny_model), "--seconds", "4", "--seed", "3"]
    assert main(args) == 0
    first = capsys.readouterr().out
    assert "simulating" in first and "hazards warned" in first
    report = Path(first.strip().splitlines()[-1].removeprefix("report: "))
    assert report.name == "report.html" and report.exists() and str(tmp_path) in str(report)
    assert main(args) == 0
    second = capsys.readouterr().out
    assert "simulating" not in second  # the cached walk
    assert second.splitlines()[-1] == first.splitlines()[-1]


def test_a_shipped_model_named_models_slash_name_is_found_from_any_folder(tmp_path, capsys, monkeypatch):
    """Found by a helper: `walkaid demo --model models/gonet-t.int8.pt` (the README's) failed outside the
    checkout with "the shipped model is not there yet", where `replay --model` found it."""
    monkeypatch.setenv("WALKAID_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--model", "models/gonet-t.int8.pt", "--seconds", "4", "--seed", "3"]) == 0
    assert "hazards warned" in capsys.readouterr().out
