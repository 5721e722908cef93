"""torch's C++ warnings (an int8 model's deprecation paragraph) stay out of replay's output unless -v."""

from __future__ import annotations

import os
import subprocess
import sys


def _replay(walk, model, out, *flags):
    env = {k: v for k, v in os.environ.items() if k != "TORCH_CPP_LOG_LEVEL"}
    return subprocess.run([sys.executable, "-m", "walkaid", *flags, "replay", str(walk), "--model", str(model), "--out", str(out),
                           "--no-video"], capture_output=True, text=True, timeout=300, env=env, cwd=out.parent)


def test_an_int8_replay_prints_no_cpp_warning_unless_verbose(sim_walk, tiny_model, tmp_path):
    quiet = _replay(sim_walk, tiny_model, tmp_path / "quiet")
    assert quiet.returncode == 0, quiet.stderr
    assert "Warning: torch.quantize_per_tensor" not in quiet.stderr and "[W" not in quiet.stderr, quiet.stderr
    loud = _replay(sim_walk, tiny_model, tmp_path / "loud", "-v")
    assert loud.returncode == 0, loud.stderr


def test_verbose_leaves_torchs_cpp_warnings_on():
    """-v still shows torch's own warnings. Asked of the setting, not of a warning: whether torch prints one at
    an int8 model's first frame depends on the CPU (where the int8 engine probe runs, it has used torch's
    once-only warning up, silently)."""
    env = {k: v for k, v in os.environ.items() if k != "TORCH_CPP_LOG_LEVEL"}
    show = ("import os, sys; from walkaid.cli import _main; _main(sys.argv[1:]); "
            "print('TORCH_CPP_LOG_LEVEL', os.environ.get('TORCH_CPP_LOG_LEVEL'))")
    for flags, level in (([], "ERROR"), (["-v"], "None")):
        done = subprocess.run([sys.executable, "-c", show, *flags], capture_output=True, text=True, timeout=60, env=env)
        assert done.returncode == 0, done.stderr
        assert done.stdout.splitlines()[-1] == f"TORCH_CPP_LOG_LEVEL {level}", done.stdout[-300:]
