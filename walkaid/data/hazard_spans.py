"""A caregiver's labels for a recorded walk: when something was in the wearer's way.

A walk recorded with ``walkaid run --record`` has no simulator truth. The caregiver who walked
beside the wearer (or who watches the recording) writes ``hazards.csv`` into the walk folder,
one row per hazard met:

    start_s,end_s,what
    12.5,16.0,box
    40.0,44.5,wall

- ``start_s``: when it came into the way, about 4.5 m ahead (seconds from the walk's start, the
  ``t_s`` of telemetry.csv; ``walkaid replay`` shows it);
- ``end_s``: when the wearer was 1 m from it (stopped, or stepped round it);
- ``what``: a word for it; ``wall`` (or ``dead_end``) is a wall met head-on, scored apart from
  hazards as for simulated walks. Lines starting with ``#`` are comments.

``spans_truth`` turns the spans into rows of truth.csv's columns: inside a span the corridor
distance falls linearly from the warning horizon at ``start_s`` to the 1 m line at ``end_s``,
so the wearer "crosses" that line at ``end_s``. As in a simulated walk's truth, the obstacle is
also there just before and just after: the same approach goes back to the clear-walking margin
beyond the horizon (not blocked, but an early warning there is no false alarm), and after
``end_s`` the wearer is at it for ``AT_HAZARD_S`` (stopping, turning away: the simulated wearer
takes 0.7-1.0 s). Everywhere else the way is clear. Everything that scores simulated walks
(``walkaid replay``'s report, ``walkaid tune``) then scores the caregiver's walk by the same
definitions (:mod:`walkaid.replay.metrics`).
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walkaid.errors import UserError
from walkaid.horizon import CLEAR_MARGIN_M, CRITICAL_M, HORIZON_M

HAZARDS_FILE = "hazards.csv"
HEADER = ("start_s", "end_s", "what")
WALL_WORDS = ("wall", "dead_end")
SECONDS_PATTERN = re.compile(r"^\d+(\.\d*)?$|^\.\d+$")  # plain decimals: float() would also take 1_0, 1e3, nan
# A span may end this long after the last frame (the end is typed by hand, to the half second).
END_SLACK_S = 0.5
_WHAT = re.compile(r"^[^\W\d_][\w -]{0,39}$")  # a letter (any language's) first, then letters, digits, spaces, _ or -
# After end_s the wearer is taken to be at the obstacle this long (blocked, at under 1 m).
AT_HAZARD_S = 1.0
# Frame times this close to end_s are at it (times summed from 1/3 s land a hair off).
SAME_TIME_S = 1e-6


@dataclass(frozen=True)
class HazardSpan:
    start_s: float
    end_s: float
    what: str
    line: int = field(default=0, compare=False)  # in hazards.csv, for messages; 0: not from a file

    @property
    def hazard_type(self) -> str:
        """The truth's hazard type: walls are ``dead_end``, as the simulator calls them."""
        return "dead_end" if self.what.lower() in WALL_WORDS else self.what


def read_hazard_spans(path: str | Path, walk_end_s: float | None = None) -> list[HazardSpan]:
    """The spans of ``hazards.csv``, in time order; any problem is one line naming the file and line."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()  # -sig: spreadsheets' "CSV UTF-8" starts with a BOM
    except UnicodeDecodeError:  # a spreadsheet's "CSV" in a legacy code page, or no text at all
        raise UserError(f"{path}: not UTF-8 text; save the hazard spans as CSV UTF-8 (start_s,end_s,what)") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read the hazard spans ({exc.strerror or exc})") from None
    rows = [(n, line) for n, line in enumerate(lines, 1) if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise UserError(f"{path}: empty; the first line must be the header {','.join(HEADER)}, then a span per line")
    if tuple(c.strip() for c in next(csv.reader([rows[0][1]]))) != HEADER:
        found = rows[0][1].strip()
        raise UserError(f"{path}:{rows[0][0]}: the first line must be the header {','.join(HEADER)} (lower case, commas), "
                        f"got {found[:60]!r}{'...' if len(found) > 60 else ''}")
    spans: list[HazardSpan] = []
    for n, line in rows[1:]:
        where = f"{path}:{n}"
        try:
            cells = [c.strip() for c in next(csv.reader([line], strict=True))]
        except csv.Error:
            raise UserError(f"{where}: a quote is not closed, or stray; a span is start_s,end_s,what") from None
        if len(cells) != 3:
            decimal_comma = len(cells) > 3 and cells[0].isdigit() and cells[1].isdigit()  # 12,5,16.0,bin
            comma = " (a decimal comma? seconds take a point: 12.5)" if decimal_comma else ""
            raise UserError(f"{where}: {len(cells)} values; a span is start_s,end_s,what{comma}")
        if not (SECONDS_PATTERN.match(cells[0]) and SECONDS_PATTERN.match(cells[1])):
            negative = any(SECONDS_PATTERN.match(c.removeprefix("-")) and c.startswith("-") for c in cells[:2])
            raise UserError(f"{where}: start_s and end_s must be numbers of seconds (like 12.5)"
                            + (" from the walk's start, 0 or more" if negative else "") + f", got {cells[0]!r}, {cells[1]!r}")
        start_s, end_s = float(cells[0]), float(cells[1])
        if not (math.isfinite(start_s) and math.isfinite(end_s)) or start_s < 0 or end_s <= start_s:
            raise UserError(f"{where}: a span needs 0 <= start_s < end_s, got {start_s:g}-{end_s:g} s")
        if walk_end_s is not None and start_s > walk_end_s:
            raise UserError(f"{where}: starts at {start_s:g} s, after the walk's end at {walk_end_s:g} s")
        if walk_end_s is not None and end_s > walk_end_s + END_SLACK_S:
            raise UserError(f"{where}: ends at {end_s:g} s, after the walk's end at {walk_end_s:g} s "
                            "(end_s is when the wearer was 1 m from it, within the walk)")
        if not _WHAT.match(cells[2]):
            raise UserError(f"{where}: what must be a word of letters, digits, spaces, _ or - (at most 40, a letter first), got {cells[2]!r}")
        if spans and start_s < spans[-1].end_s:
            raise UserError(f"{where}: starts at {start_s:g} s, before the previous span ends at {spans[-1].end_s:g} s "
                            "(spans are in time order and do not overlap)")
        spans.append(HazardSpan(start_s, end_s, cells[2], n))
    return spans


def spans_truth(spans: list[HazardSpan], frame: np.ndarray, t_s: np.ndarray, truth_dtype: np.dtype,
                horizon_m: float = HORIZON_M, critical_m: float = CRITICAL_M,
                clear_margin_m: float = CLEAR_MARGIN_M, source: str | Path = HAZARDS_FILE) -> np.ndarray:
    """Truth rows of ``truth_dtype`` (walkaid.data.walk.TRUTH_DTYPE, passed in: walk.py imports this
    module, so importing it back would be a cycle) for frames at ``t_s``, from the caregiver's spans.

    Inside a span the distance falls linearly from ``horizon_m`` at its start through
    ``critical_m`` at its end, and on, down to 0, while the wearer is at it: ``AT_HAZARD_S`` (at
    least a frame interval, and at least to the first frame at or after the end) after the end,
    so the crossing lies between two rows and is found at ``end_s``. A span that ends after the
    last frame is taken to end at it. Those rows are the span's own. Before its start the same
    line runs back to ``horizon_m + clear_margin_m`` (not blocked), in rows no span owns, the
    nearer thing counting where two approaches meet. Each span is its own encounter: the time at
    one hazard is cut short so that the row before the next span is not blocked, and spans too
    close for that are refused with one line naming ``source``.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    truth = np.zeros(len(t_s), truth_dtype)
    truth["frame"], truth["t_s"] = frame, t_s
    truth["traversable"] = 1
    truth["hazard_distance_m"] = truth["hazard_bearing_deg"] = truth["corridor_distance_m"] = np.nan
    if not len(t_s):
        return truth
    period_s = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.0
    tail_s = max(period_s, AT_HAZARD_S)
    placed: list[_Placed] = []
    for k, span in enumerate(spans, 1):
        end = min(span.end_s, float(t_s[-1]))
        if span.start_s > end:  # after the last frame: nothing of it was recorded
            continue
        frameless = not ((t_s >= span.start_s - SAME_TIME_S) & (t_s <= span.end_s + SAME_TIME_S)).any()
        if frameless and span.end_s - span.start_s < 2 * period_s:  # not a gap in the recording: a typo
            before, after = t_s[t_s < span.start_s], t_s[t_s > span.end_s]
            near = " and ".join(f"{v:.2f} s" for v in (before[-1:].tolist() + after[:1].tolist()))
            raise UserError(f"{source}:{span.line}: {span.start_s:g}-{span.end_s:g} s holds no frame of the walk (the nearest "
                            f"at {near}): a thing met lies in the way for seconds; times are seconds from the walk's "
                            "start (minutes typed as seconds?)")
        at_line = int(np.searchsorted(t_s, end - SAME_TIME_S, side="left"))  # the first row at or after the end: at 1 m or nearer
        last = max(at_line, int(np.searchsorted(t_s, end + tail_s, side="right")) - 1)
        rows = np.arange(int(np.searchsorted(t_s, span.start_s, side="left")), last + 1)
        placed.append(_Placed(k, span, end, (horizon_m - critical_m) / max(end - span.start_s, 1e-9), rows, at_line))
    for a, b in zip(placed, placed[1:]):
        if a.at_line >= b.rows[0] - 1:
            after = t_s[min(a.at_line + 1, len(t_s) - 1)]
            raise UserError(
                f"{source}:{b.span.line}: starts at {b.span.start_s:g} s, too soon after the span that ends at "
                f"{a.span.end_s:g} s to be scored apart: a frame must come between the wearer at the first and the next "
                f"in the way (start it at {math.floor(after * 100) / 100 + 0.01:.2f} s or later)")
        a.rows = a.rows[a.rows < b.rows[0] - 1]
    owned = np.zeros(len(t_s), bool)
    for p in placed:
        _write_approach(truth, p, p.rows, horizon_m, critical_m)
        owned[p.rows] = True
    for p in placed:
        before = np.flatnonzero((t_s >= p.span.start_s - clear_margin_m / p.rate) & (t_s < p.span.start_s) & ~owned)
        farther = truth["corridor_distance_m"][before] <= critical_m + p.rate * (p.end_s - t_s[before])
        _write_approach(truth, p, before[~farther], horizon_m, critical_m)
    return truth


@dataclass
class _Placed:
    """One span laid on the walk's rows: ``end_s`` within the walk, metres per second of approach,
    its own rows and the first of them at the 1 m line."""

    k: int
    span: HazardSpan
    end_s: float
    rate: float
    rows: np.ndarray
    at_line: int


def _write_approach(truth: np.ndarray, p: _Placed, rows: np.ndarray, horizon_m: float, critical_m: float) -> None:
    distance = np.maximum(critical_m + p.rate * (p.end_s - truth["t_s"][rows]), 0.0)
    distance[rows == p.at_line] = np.minimum(distance[rows == p.at_line], critical_m)  # a hair before the end is at it
    truth["corridor_distance_m"][rows] = truth["hazard_distance_m"][rows] = distance
    truth["hazard_bearing_deg"][rows] = 0.0
    truth["hazard_id"][rows] = f"{p.span.what}-{p.k}"  # the caregiver's word, numbered: "wall-3" is the third span
    truth["hazard_type"][rows] = p.span.hazard_type
    truth["traversable"][rows] = (distance > horizon_m).astype(np.int8)
