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
_WHAT = re.compile(r"^[A-Za-z][A-Za-z0-9 _-]{0,39}$")
# After end_s the wearer is taken to be at the obstacle this long (blocked, at under 1 m).
AT_HAZARD_S = 1.0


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
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the hazard spans ({exc})") from None
    rows = [(n, line) for n, line in enumerate(lines, 1) if line.strip() and not line.lstrip().startswith("#")]
    if not rows or tuple(c.strip() for c in next(csv.reader([rows[0][1]]))) != HEADER:
        raise UserError(f"{path}: the first line must be the header {','.join(HEADER)}")
    spans: list[HazardSpan] = []
    for n, line in rows[1:]:
        where = f"{path}:{n}"
        try:
            cells = [c.strip() for c in next(csv.reader([line], strict=True))]
        except csv.Error:
            raise UserError(f"{where}: a quote is not closed, or stray; a span is start_s,end_s,what") from None
        if len(cells) != 3:
            raise UserError(f"{where}: {len(cells)} values; a span is start_s,end_s,what")
        if not (SECONDS_PATTERN.match(cells[0]) and SECONDS_PATTERN.match(cells[1])):
            raise UserError(f"{where}: start_s and end_s must be numbers of seconds (like 12.5), got {cells[0]!r}, {cells[1]!r}")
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
    ``critical_m`` at its end. The same line runs on, down to 0, for ``AT_HAZARD_S`` (at least a
    frame interval) after the end, so the crossing lies between two rows and is found at
    ``end_s``; a span that ends after the last frame is taken to end at it. The rows from a span's
    start to the end of that time at it are the span's own. Before its start the line runs back
    to ``horizon_m + clear_margin_m`` (not blocked), in rows no span owns. Each span is its own
    encounter: the time at one hazard is cut short so that a row between it and the next span
    is not blocked, and spans too close for that are refused with one line naming ``source``.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    truth = np.zeros(len(t_s), truth_dtype)
    truth["frame"], truth["t_s"] = frame, t_s
    truth["traversable"] = 1
    truth["hazard_distance_m"] = truth["hazard_bearing_deg"] = truth["corridor_distance_m"] = np.nan
    if not len(t_s):
        return truth
    step = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.0
    end_s = [min(span.end_s, float(t_s[-1])) for span in spans]
    rate = [(horizon_m - critical_m) / (span.end_s - span.start_s) for span in spans]  # metres per second of approach
    own = [np.flatnonzero((t_s >= span.start_s) & (t_s <= end + max(step, AT_HAZARD_S))) for span, end in zip(spans, end_s)]
    for k in range(len(spans) - 1):
        if not (len(own[k]) and len(own[k + 1])):
            continue
        first_next = own[k + 1][0]
        reached = own[k][t_s[own[k]] >= end_s[k] - 1e-9]  # the rows at 1 m or nearer
        if not len(reached) or reached[0] >= first_next - 1:
            raise UserError(
                f"{source}:{spans[k + 1].line}: starts at {spans[k + 1].start_s:g} s, too soon after the span that ends at "
                f"{spans[k].end_s:g} s to be scored apart (start it at least {2 * step:.2f} s, two frame intervals, after "
                "that end: the next thing came into the way once the wearer had turned from the first)")
        own[k] = own[k][own[k] < first_next - 1]  # the row before the next span is not blocked: two encounters
    owned = np.zeros(len(t_s), bool)
    for k, (span, end, rows) in enumerate(zip(spans, end_s, own), 1):
        r = rate[k - 1]
        before = np.flatnonzero((t_s >= span.start_s - clear_margin_m / r) & (t_s < span.start_s))
        for idx, blocked_part in ((before, False), (rows, True)):
            distance = np.maximum(critical_m + r * (end - t_s[idx]), 0.0)
            if not blocked_part:  # an approach's margin goes only where no span is, and the nearer thing counts
                keep = ~owned[idx] & ~(truth["corridor_distance_m"][idx] <= distance)
                idx, distance = idx[keep], distance[keep]
            truth["corridor_distance_m"][idx] = truth["hazard_distance_m"][idx] = distance
            truth["hazard_bearing_deg"][idx] = 0.0
            truth["hazard_id"][idx] = f"span-{k}"
            truth["hazard_type"][idx] = span.hazard_type
            truth["traversable"][idx] = (distance > horizon_m).astype(np.int8)
        owned[rows] = True
    return truth
