"""The one output shape of every ``walkaid bench`` command.

A benchmark gives ``settings`` (what it was asked to measure) and ``results`` (what it
measured); :func:`envelope` adds its name and the machine, so results from different days
and machines can be compared and told apart:

    {"format": "walkaid-bench/1", "bench": "model", "settings": {...}, "results": {...},
     "machine": {"walkaid", "python", "torch", "platform", "cpu", "logical_cpus", "measured_at"}}

``--json`` prints that as JSON instead of the table; ``--json OUT`` prints the table and
writes the JSON to OUT (a new file: an existing one is refused before anything is measured).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

from walkaid import __version__
from walkaid.errors import UserError
from walkaid.outdir import require_new_file

FORMAT = "walkaid-bench/1"
STDOUT = "-"


def add_json_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", nargs="?", const=STDOUT, metavar="OUT",
                        help="print the figures as JSON instead of the table; --json OUT prints the table and writes "
                             "the JSON to the new file OUT")


def check_json_target(target: str | None) -> None:
    """Refuse a ``--json OUT`` that cannot be written, before minutes of measuring."""
    if target is None or target == STDOUT:
        return
    require_new_file(target, "--json")


def machine() -> dict[str, Any]:
    """What the figures depend on besides the code: versions, the CPU, when."""
    torch = sys.modules.get("torch")  # only named if the benchmark used it
    return {
        "walkaid": __version__,
        "python": platform.python_version(),
        "torch": getattr(torch, "__version__", None),
        "platform": platform.platform(),
        "cpu": _cpu_name(),
        "logical_cpus": os.cpu_count(),
        "measured_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def envelope(bench: str, settings: dict[str, Any], results: dict[str, Any]) -> dict[str, Any]:
    return {"format": FORMAT, "bench": bench, "settings": settings, "results": results, "machine": machine()}


def emit(report: dict[str, Any], table: str, target: str | None) -> None:
    """Print the table (or, for a bare ``--json``, the JSON); write ``--json OUT``."""
    from walkaid.jsonsafe import json_safe

    text = json.dumps(json_safe(report), indent=1, allow_nan=False)  # a figure not measured is null, never NaN
    if target == STDOUT:
        print(text)
        return
    print(table)
    if target is not None:
        try:
            Path(target).parent.mkdir(parents=True, exist_ok=True)
            with open(target, "x", encoding="utf-8") as f:  # "x": never replaces a file that appeared meanwhile
                f.write(text + "\n")
        except OSError as exc:  # the table above is printed: only the file is lost
            raise UserError(f"--json {target}: cannot write ({exc.strerror or exc})") from None
        print(f"wrote {target}")
