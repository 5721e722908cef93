"""``walkaid bench model``: the report's shape on a tiny exported model (never its timings)."""

import json

from walkaid.cli import main


def test_the_table_and_the_json_file_carry_the_model_the_fp32_reference_and_the_targets(tiny_model, tmp_path, capsys):
    out = tmp_path / "model.json"
    argv = ["bench", "model", str(tiny_model), "--frames", "3", "--reference-frames", "2", "--json", str(out)]
    assert main(argv) == 0
    table = capsys.readouterr().out
    assert "targets (GONet+T int8, 128 px, w = 64, 1 thread; measured: image size 32, width 8):" in table
    assert "ms median" in table and "MiB peak RSS" in table and "max |dp| at export" in table
    assert "fp32 reference (nets as trained)" in table and f"wrote {out}" in table

    report = json.loads(out.read_text())
    assert report["format"] == "walkaid-bench/1" and report["bench"] == "model"
    assert report["settings"] == {"model": str(tiny_model), "threads": 1, "frames": 3, "reference_frames": 2}
    assert {"walkaid", "python", "torch", "platform", "cpu", "logical_cpus", "measured_at"} <= set(report["machine"])
    results = report["results"]
    model, reference = results["exported"], results["fp32_reference"]
    assert model["precision"] == "int8" and reference["precision"] == "fp32"
    assert model["frames"] == 3 and reference["frames"] == 2  # each row measured what it was asked to
    for row in (model, reference):
        assert {"median_ms", "p99_ms", "mean_ms", "hz", "peak_rss_mib", "load_s"} <= set(row)
        assert f"{row['median_ms']:.2f}" in table  # the table shows the figures the file holds
    targets = results["targets"]
    assert targets["same_size"] is False  # the tiny test model is 32 px, the targets are for 128 px
    assert targets["max_abs_dp"]["measured"] == results["verification"]["max_abs_dp"]
    assert targets["max_abs_dp"]["met"] == (results["verification"]["max_abs_dp"] <= 0.02)
    assert targets["median_ms"] == {"measured": model["median_ms"], "limit": 5.0, "met": model["median_ms"] <= 5.0}
    # another size is never "met": the target is not about it (found by a tester)
    assert " met" not in table.split("targets (")[1] and "the limit, but the target is for the file and setting above" in table


def test_the_targets_are_met_only_by_the_file_and_setting_they_are_for():
    """Found by an audit: an fp32 file of the right size at 8 threads printed "met" for all three."""
    from walkaid.bench.model import targets

    def measured(precision, threads, size=128, width=64):
        return {"image_size": size, "width": width, "threads": threads, "verification": {"max_abs_dp": 0.0},
                "exported": {"precision": precision, "median_ms": 1.0, "peak_rss_mib": 100.0}}

    assert targets(measured("int8", 1))["same_size"] is True
    assert targets(measured("fp32", 8))["differs"] == ["precision fp32", "threads 8"]
    assert targets(measured("int8", 1, size=64, width=32))["differs"] == ["image size 64", "width 32"]


def test_p99_is_interpolated_not_the_largest_of_a_hundred():
    from walkaid.bench.model import step_figures

    figures = step_figures([t / 1000 for t in range(1, 101)])  # 1..100 ms
    assert figures["median_ms"] == 50.5 and figures["p99_ms"] == 99.01 and figures["mean_ms"] == 50.5
    assert figures["hz"] == round(1000 / 50.5, 1)


def test_a_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    assert main(["bench", "model", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.pt: not a readable model file" in err[0]
