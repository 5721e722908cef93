"""``walkaid bench model``: the report's shape on a tiny exported model (never its timings)."""

import json

from walkaid.cli import main


def test_json_has_the_envelope_the_exported_model_and_the_fp32_reference(tiny_model, capsys):
    assert main(["bench", "model", str(tiny_model), "--frames", "3", "--reference-frames", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["format"] == "walkaid-bench/1" and report["bench"] == "model"
    assert report["settings"] == {"model": str(tiny_model), "threads": 1, "frames": 3, "reference_frames": 2}
    assert {"walkaid", "python", "torch", "platform", "cpu", "logical_cpus", "measured_at"} <= set(report["machine"])
    results = report["results"]
    model, reference = results["exported"], results["fp32_reference"]
    assert model["precision"] == "int8" and reference["precision"] == "fp32"
    assert model["frames"] == 3 and reference["frames"] == 2  # each row measured what it was asked to
    for row in (model, reference):
        assert {"median_ms", "p99_ms", "mean_ms", "hz", "peak_rss_mib", "load_s"} <= set(row)
    targets = results["targets"]
    assert targets["same_size"] is False  # the tiny test model is 32 px, the targets are for 128 px
    assert targets["max_abs_dp"]["measured"] == results["verification"]["max_abs_dp"]
    assert targets["max_abs_dp"]["met"] == (results["verification"]["max_abs_dp"] <= 0.02)
    assert targets["median_ms"] == {"measured": model["median_ms"], "limit": 5.0, "met": model["median_ms"] <= 5.0}


def test_table_names_each_target_and_json_file_holds_the_same_report(tiny_model, tmp_path, capsys):
    out = tmp_path / "model.json"
    assert main(["bench", "model", str(tiny_model), "--frames", "2", "--reference-frames", "0", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "targets (GONet+T int8, 128 px, w = 64, 1 thread; this file is another size):" in table
    assert "ms median" in table and "MiB peak RSS" in table and "max |dp| at export" in table
    assert f"wrote {out}" in table
    report = json.loads(out.read_text())
    assert report["bench"] == "model" and report["results"]["exported"]["frames"] == 2
    assert "fp32_reference" not in report["results"]  # --reference-frames 0 skips it


def test_a_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    assert main(["bench", "model", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.pt: not a readable model file" in err[0]
