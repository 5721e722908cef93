import json

from walkaid.cli import main


def test_bench_reports_model_and_fp32_reference_from_separate_processes(exported, capsys):
    assert main(["bench", str(exported["int8"]), "--frames", "5", "--reference-frames", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    model, reference = result["exported"], result["fp32_reference"]
    assert model["precision"] == "int8" and model["engine"] == "x86" and reference["precision"] == "fp32"
    assert model["frames"] == 5 and reference["frames"] == 3
    for r in (model, reference):
        assert 0 < r["median_ms"] <= r["p99_ms"] and abs(r["hz"] - 1e3 / r["median_ms"]) < 1
        assert r["peak_rss_mib"] >= result["import_torch_rss_mib"] > 50
    assert result["speedup"] > 0
    targets = result["targets"]
    assert targets["same_size"] is False  # the tiny test model is 32 px, the targets are for 128 px
    assert targets["max_abs_dp"]["measured"] == result["verification"]["max_abs_dp"]
    assert targets["max_abs_dp"]["met"] == (result["verification"]["max_abs_dp"] <= 0.02)
    assert targets["median_ms"] == {"measured": model["median_ms"], "limit": 5.0, "met": model["median_ms"] <= 5.0}


def test_bench_table_names_each_target(exported, capsys):
    assert main(["bench", str(exported["fp32"]), "--frames", "3", "--reference-frames", "0"]) == 0
    out = capsys.readouterr().out
    assert "targets (GONet+T int8, 128 px, w = 64, 1 thread; this file is another size):" in out
    assert "ms median" in out and "MiB peak RSS" in out and "max |dp| at export" in out


def test_bench_of_a_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    assert main(["bench", str(bad)]) == 2
    assert "bad.pt: not a readable model file" in capsys.readouterr().err
