"""The package works from a wheel: built from a copy of the checkout, installed into a fresh venv
outside it, ``walkaid demo`` plays the real sounds with the shipped model.

Offline: the wheel is built without build isolation, and the venv reuses this environment's
dependencies (torch, OpenCV, ...) through a .pth file pointing at links to them, leaving out
this environment's own walkaid, so the only walkaid the venv can import is the installed wheel.
"""

import json
import os
import shutil
import site
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import walkaid

CHECKOUT = Path(walkaid.__file__).resolve().parents[1]
BUILD_INPUTS = ("walkaid", "models", "sounds", "pyproject.toml", "setup.py", "MANIFEST.in", "README.md")
SHIPPED_SOUNDS = ("ready", "alive", "hazard", "urgent", "fault", "recovered")


def _run(argv, **kwargs) -> subprocess.CompletedProcess:
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300, **kwargs)
    assert done.returncode == 0, f"{argv[:3]} failed ({done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    return done


def _copy_checkout(target: Path) -> Path:
    target.mkdir()
    for name in BUILD_INPUTS:
        source = CHECKOUT / name
        if source.is_dir():
            shutil.copytree(source, target / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "_shipped"))
        else:
            shutil.copy2(source, target / name)
    return target


def _dependencies_without_walkaid(target: Path) -> Path:
    """Links to everything in this environment's site-packages except walkaid's own entries."""
    target.mkdir()
    for folder in map(Path, site.getsitepackages()):
        for entry in folder.iterdir():
            lowered = entry.name.lower()
            if lowered.startswith(("walkaid", "__editable__", "_walkaid")) or entry.suffix == ".pth" or (target / entry.name).exists():
                continue
            (target / entry.name).symlink_to(entry)
    return target


def test_a_wheel_installed_outside_the_checkout_runs_the_demo_with_the_shipped_files(tmp_path):
    source = _copy_checkout(tmp_path / "src")  # building writes build/ and *.egg-info: never into the checkout
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
          "-w", str(tmp_path / "wheel"), str(source)])
    wheel = next((tmp_path / "wheel").glob("walkaid-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {f"walkaid/_shipped/sounds/{s}.wav" for s in SHIPPED_SOUNDS} <= names
    assert {"walkaid/_shipped/models/gonet-t.fp32.pt", "walkaid/_shipped/models/gonet-t.int8.pt"} <= names

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    purelib = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"]).stdout.strip())
    (purelib / "walkaid-test-dependencies.pth").write_text(str(_dependencies_without_walkaid(tmp_path / "deps")) + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index", str(wheel)])

    elsewhere = tmp_path / "elsewhere"  # no models/ or sounds/ here: only the installed copies can be found
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("WALKAID_", "PYTHON"))}
    env.update(WALKAID_CACHE=str(tmp_path / "cache"), OMP_NUM_THREADS="1")
    found = json.loads(_run([str(python), "-c", (
        "import json, walkaid; from walkaid.resources import shipped_dir; from walkaid.runtime.sounds import SoundBank; "
        "from walkaid.runtime.model import resolve_model_path; bank = SoundBank(); "
        "print(json.dumps({'package': walkaid.__file__, 'sounds': str(bank.directory), "
        "'model': str(resolve_model_path('models/gonet-t.fp32.pt')), "
        "'lengths': sorted({len(x) for x in bank.samples.values()})}))")], cwd=elsewhere, env=env).stdout)
    installed = purelib / "walkaid"
    assert Path(found["package"]).parent == installed  # the wheel's walkaid, not the checkout's
    assert Path(found["sounds"]) == installed / "_shipped" / "sounds"
    assert Path(found["model"]) == installed / "_shipped" / "models" / "gonet-t.fp32.pt"
    assert len(found["lengths"]) >= 4  # real sounds differ in length; the fallback is one beep six times

    report = tmp_path / "report"
    demo = _run([str(env_dir / "bin" / "walkaid"), "demo", "--seconds", "8", "--out", str(report)], cwd=elsewhere, env=env)
    assert "making it from its signal" not in demo.stderr and "unusable" not in demo.stderr
    assert "replayed" in demo.stdout
    summary = json.loads((report / "summary.json").read_text())
    assert Path(summary["model"]) == installed / "_shipped" / "models" / "gonet-t.fp32.pt"
    assert (report / "audio.wav").stat().st_size > 44
