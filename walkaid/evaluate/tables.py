"""Writing a suite's results: results.md (tables), results.json (every number), PNG plots.

Every number in the files comes from the suite's own computation: a :class:`Report` collects
tables (rows of dicts), notes, seeds and data fingerprints, and writes them together with the
command that regenerates them. Nothing is typed in by hand.
"""

from __future__ import annotations

import json
import math
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from walkaid import __version__
from walkaid.jsonsafe import json_safe
from walkaid.outdir import atomic_file, atomic_write_text


def fmt(value: Any, kind: str = "") -> str:
    """A table cell: percentages for kind 'pct', '-' for missing values."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if kind == "pct":
        return f"{100 * value:.1f}%"
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)


@dataclass
class Table:
    """One markdown table: ``columns`` are (key, header, kind) with kind '' or 'pct'."""

    title: str
    columns: list[tuple[str, str, str]]
    rows: list[dict] = field(default_factory=list)
    caption: str = ""

    def markdown(self) -> list[str]:
        lines = [f"## {self.title}", ""]
        if self.caption:
            lines += [self.caption, ""]
        lines.append("| " + " | ".join(h.replace("|", "\\|") for _, h, _ in self.columns) + " |")
        lines.append("|" + "---|" * len(self.columns))
        for row in self.rows:
            lines.append("| " + " | ".join(fmt(row.get(k), kind).replace("|", "\\|") for k, _, kind in self.columns) + " |")
        return lines + [""]


class Report:
    """Everything one suite writes into its ``--out`` folder."""

    def __init__(self, suite: str, out_dir: str | Path, command: str, title: str):
        self.suite, self.out, self.command, self.title = suite, Path(out_dir), command, title
        self.tables: list[Table] = []
        self.notes: list[str] = []
        self.figures: list[tuple[str, str]] = []  # (file name, caption)
        self.data: dict[str, Any] = {}  # extra numbers for results.json
        self.seeds: dict[str, Any] = {}
        self.fingerprints: dict[str, str] = {}
        self.unavailable: list[dict] = []  # rows that could not be produced, and why
        self.started = time.monotonic()

    def table(self, title: str, columns: list[tuple[str, str, str]], caption: str = "") -> Table:
        t = Table(title, columns, caption=caption)
        self.tables.append(t)
        return t

    def note(self, text: str) -> None:
        self.notes.append(text)

    def missing(self, row: str, reason: str) -> None:
        """A row the suite could not produce (never a made-up number)."""
        self.unavailable.append({"row": row, "reason": reason})

    def figure_path(self, name: str, caption: str) -> Path:
        self.out.mkdir(parents=True, exist_ok=True)
        self.figures.append((name, caption))
        return self.out / name

    def write(self) -> Path:
        """Write results.md and results.json (atomically); returns the markdown path."""
        self.out.mkdir(parents=True, exist_ok=True)
        elapsed = round(time.monotonic() - self.started, 1)
        md = [f"# {self.title}", "", f"Regenerate: `{self.command}`", ""]
        if self.fingerprints:
            md += ["Data: " + "; ".join(f"{k} `{v[:16]}`" for k, v in self.fingerprints.items()) + ".", ""]
        if self.seeds:
            md += ["Seeds: " + ", ".join(f"{k} {v}" for k, v in self.seeds.items()) + ".", ""]
        for t in self.tables:
            md += t.markdown()
        if self.unavailable:
            md += ["## Not produced", ""] + [f"- **{u['row']}**: {u['reason']}" for u in self.unavailable] + [""]
        if self.notes:
            md += ["## Notes", ""] + [f"- {n}" for n in self.notes] + [""]
        for name, caption in self.figures:
            md += [f"![{caption}]({name})", "", caption, ""]
        md.append(f"Written by walkaid {__version__} on {platform.node() or 'this machine'}, {time.strftime('%Y-%m-%d %H:%M')}, in {elapsed} s.")
        payload = {
            "format": "walkaid-evaluation/1", "suite": self.suite, "command": self.command, "title": self.title,
            "walkaid_version": __version__, "written": time.strftime("%Y-%m-%d %H:%M:%S"), "elapsed_s": elapsed,
            "seeds": self.seeds, "data_fingerprints": self.fingerprints,
            "tables": [{"title": t.title, "columns": [k for k, _, _ in t.columns], "rows": t.rows} for t in self.tables],
            "unavailable": self.unavailable, "notes": self.notes, "figures": [n for n, _ in self.figures], **self.data,
        }
        atomic_write_text(self.out / "results.md", "\n".join(md) + "\n")  # results.json last: it says the set is whole
        atomic_write_text(self.out / "results.json", json.dumps(json_safe(payload), indent=2, allow_nan=False) + "\n")
        return self.out / "results.md"


def pyplot():
    """matplotlib's pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path, dpi: int = 100) -> Path:
    with atomic_file(path, suffix=".tmp.png") as tmp:  # matplotlib reads the format from the name's end
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    pyplot().close(fig)
    return path


def bar_chart(path: Path, groups: list[str], series: dict[str, list[float | None]], ylabel: str, title: str) -> Path:
    """Grouped bars: one group per x label, one bar per series (missing values left out)."""
    import numpy as np

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(5.0, 0.9 * len(groups) + 2), 3.6))
    width = 0.8 / max(1, len(series))
    x = np.arange(len(groups))
    for i, (name, values) in enumerate(series.items()):
        v = np.array([np.nan if a is None else a for a in values], float)
        ax.bar(x + (i - (len(series) - 1) / 2) * width, v, width, label=name)
    ax.set_xticks(x)
    ax.set_xticklabels(groups, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.set_ylim(0, 1.05)
    ax.axhline(0.5, color="grey", lw=0.8, ls=":")
    ax.legend(fontsize=8)
    return save_figure(fig, path)
