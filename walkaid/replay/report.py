"""The replay report: ``timeline.png`` (p over time, like the paper's figure of predictions over
time), ``report.html`` with the summary metrics, and thumbnails around the first
``MAX_EVENTS_SHOWN`` (12) missed hazards, false alarms and fault onsets each, taken from
``annotated.mp4`` (so they show I' and the state too).
"""

from __future__ import annotations

import html
import logging
from pathlib import Path
from typing import Any

import numpy as np

from walkaid.replay.metrics import REFERENCES
from walkaid.threads import open_video

log = logging.getLogger(__name__)

# Thumbnails: these offsets (seconds) around a false alarm's onset / a missed hazard's deadline.
FALSE_ALARM_OFFSETS_S = (-1.0, 0.0, 1.0)
MISSED_OFFSETS_S = (-2.0, -1.0, 0.0)
FAULT_OFFSETS_S = (-1.0, 0.0)  # ... and a fault's first tick (what the camera showed as it was lost)
MAX_EVENTS_SHOWN = 12  # per kind; a report of a long bad walk stays readable
THUMB_WIDTH_PX = 320
# Why a hazard was missed (walkaid.replay.metrics.MISSED_BECAUSE), in the console's words.
MISSED_TEXT = {"unseen": "p never below 0.5", "late": "p fell too late", "not_held": "p fell, the alarm did not hold"}


def _spans(mask: np.ndarray, t_s: np.ndarray, step_s: float) -> list[tuple[float, float]]:
    """[start, end) times of the runs of True in ``mask`` (rows at ``t_s``, each ``step_s`` long)."""
    spans = []
    start = None
    for i, on in enumerate(mask):
        if on and start is None:
            start = t_s[i]
        if not on and start is not None:
            spans.append((start, t_s[i]))
            start = None
    if start is not None:
        spans.append((start, t_s[-1] + step_s))
    return spans


def missed_encounters(metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """Every scored encounter not warned in time, hazards and walls met head-on, in walk order."""
    return sorted((e for e in metrics.get("encounters", []) if not e["warned"]), key=lambda e: e["crossing_t_s"])


def fault_onsets(arrays: dict[str, np.ndarray]) -> list[tuple[float, str]]:
    """(walk time, what) of each fault's first tick: when the wearer first heard the fault sound for it."""
    fault = arrays.get("fault")
    if fault is None:
        return []
    return [(float(arrays["t_s"][i]), str(fault[i])) for i in range(len(fault)) if fault[i] and (i == 0 or not fault[i - 1])]


def plot_timeline(path: Path, arrays: dict[str, np.ndarray], truth: np.ndarray | None, summary: dict[str, Any]) -> Path:
    """p(t), ground-truth unsafe spans shaded, the UNSAFE state, warnings, misses and false alarms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_s, p = arrays["t_s"], arrays["p"]
    step_s = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 1.0
    h = summary["hysteresis"]
    fig, ax = plt.subplots(figsize=(min(24, max(8, (t_s[-1] - t_s[0]) / 10 + 4)), 3.6), dpi=100)
    if truth is not None and len(truth):
        frame_step_s = float(np.median(np.diff(truth["t_s"]))) if len(truth) > 1 else step_s
        for i, (a, b) in enumerate(_spans(truth["traversable"] == 0, truth["t_s"], frame_step_s)):
            ax.axvspan(a, b, color="tab:red", alpha=0.15, lw=0, label="truth: not traversable" if i == 0 else None)
    elif np.any(arrays["truth"] >= 0):
        for i, (a, b) in enumerate(_spans(arrays["truth"] == 0, t_s, step_s)):
            ax.axvspan(a, b, color="tab:red", alpha=0.15, lw=0, label="label: not traversable" if i == 0 else None)
    for i, (a, b) in enumerate(_spans(arrays["unsafe"], t_s, step_s)):
        ax.axvspan(a, b, ymin=0.0, ymax=0.04, color="tab:orange", lw=0, label="state UNSAFE" if i == 0 else None)
    ax.plot(t_s, p, color="tab:blue", lw=1.2, label="p(traversable)")
    ax.axhline(h["t_enter"], color="tab:red", ls="--", lw=0.8, label=f"t_enter {h['t_enter']:g}")
    ax.axhline(h["t_exit"], color="tab:green", ls="--", lw=0.8, label=f"t_exit {h['t_exit']:g}")
    warn_t = t_s[arrays["hazard_sound"]]
    if warn_t.size:
        ax.plot(warn_t, np.full(warn_t.size, 1.04), "v", color="tab:red", ms=6, clip_on=False, label="warning sound")
    if "fault" in arrays:
        for i, (a, b) in enumerate(_spans(arrays["fault"].astype(bool), t_s, step_s)):
            ax.axvspan(a, b, color="0.5", alpha=0.3, lw=0, label="fault (the fault sound: do not rely on the aid)" if i == 0 else None)
    metrics = summary.get("metrics") or {}
    missed = [m["crossing_t_s"] for m in missed_encounters(metrics)]
    if missed:
        ax.plot(missed, np.full(len(missed), -0.06), "X", color="black", ms=8, clip_on=False, label="missed hazard or wall (at 1 m)")
    false_t = metrics.get("false_alarm_t_s", [])
    if false_t:
        ax.plot(false_t, np.full(len(false_t), 1.04), "v", color="tab:purple", ms=8, clip_on=False, label="false alarm")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlim(t_s[0], t_s[-1] + step_s)
    ax.set_xlabel("walk time (s)")
    ax.set_ylabel("p(traversable)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _thumbnail_requests(arrays: dict[str, np.ndarray], metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """One entry per shown event: its kind, time, description and the tick indices to show."""
    t_s = arrays["t_s"]
    events: list[dict[str, Any]] = []

    def ticks_at(times: list[float]) -> list[int]:
        return sorted({int(np.argmin(np.abs(t_s - t))) for t in times})

    d = metrics.get("definitions") or {}
    for m in missed_encounters(metrics)[:MAX_EVENTS_SHOWN]:
        at = m["crossing_t_s"]
        because = _because(m)
        events.append({"kind": "missed", "t_s": at, "ticks": ticks_at([at + o for o in MISSED_OFFSETS_S]),
                       "text": f"{m['hazard_type'] or 'hazard'} {m['hazard_id']}: not warned {d['lead_s']:g} s before "
                               f"the walker was within {d['critical_m']:g} m of it{because}"})
    for at in metrics.get("false_alarm_t_s", [])[:MAX_EVENTS_SHOWN]:
        events.append({"kind": "false alarm", "t_s": at, "ticks": ticks_at([at + o for o in FALSE_ALARM_OFFSETS_S]),
                       "text": "warning while walking clear"})
    for at, what in fault_onsets(arrays)[:MAX_EVENTS_SHOWN]:
        events.append({"kind": "fault", "t_s": at, "ticks": ticks_at([at + o for o in FAULT_OFFSETS_S]), "text": what})
    return events


def write_thumbnails(out: Path, events: list[dict[str, Any]]) -> None:
    """Cut the requested ticks out of annotated.mp4 (one video frame per tick) as small JPEGs."""
    import cv2

    wanted = sorted({tick for e in events for tick in e["ticks"]})
    video = out / "annotated.mp4"
    if not wanted or not video.exists():
        return
    folder = out / "thumbs"
    folder.mkdir(exist_ok=True)
    capture = open_video(video)
    files: dict[int, str] = {}
    try:
        index, want = 0, iter(wanted)
        target = next(want, None)
        while target is not None:
            ok = capture.grab()
            if not ok:
                break
            if index == target:
                ok, image = capture.retrieve()
                if ok:
                    height = int(round(image.shape[0] * THUMB_WIDTH_PX / image.shape[1]))
                    image = cv2.resize(image, (THUMB_WIDTH_PX, height), interpolation=cv2.INTER_AREA)
                    name = f"thumbs/tick-{index:06d}.jpg"
                    cv2.imwrite(str(out / name), image, [cv2.IMWRITE_JPEG_QUALITY, 85])
                    files[index] = name
                target = next(want, None)
            index += 1
    finally:
        capture.release()
    for e in events:
        e["files"] = [files[t] for t in e["ticks"] if t in files]


def _fmt(value: Any, digits: int = 2, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


def _percent(fraction: float | None) -> str:
    return "–" if fraction is None or not np.isfinite(fraction) else f"{100 * fraction:.0f}%"


def _rows(pairs: list[tuple[str, str]]) -> str:
    return "\n".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in pairs)


LINKED_FILES = ("annotated.mp4", "audio.wav", "timeline.csv", "events.jsonl", "summary.json")


def render_html(summary: dict[str, Any], events: list[dict[str, Any]], files: tuple[str, ...] = LINKED_FILES) -> str:
    """The report page (self-contained apart from the PNG, thumbnails and linked outputs beside it)."""
    metrics = summary.get("metrics") or {}
    speed = summary.get("speed") or {}
    h = summary["hysteresis"]
    overview = [
        ("input", f"{summary['input']} ({summary['kind']})"),
        ("model", str(summary.get("model"))),
        ("hysteresis", f"t_enter {h['t_enter']:g}, t_exit {h['t_exit']:g}, dwell_enter {h['dwell_enter_s']:g} s, dwell_exit {h['dwell_exit_s']:g} s"),
        ("ticks", f"{summary['ticks']} at {summary['inference_hz']:g} Hz ({summary['ticks'] / summary['inference_hz']:.1f} s of walk)"),
        ("sounds", ", ".join(f"{k} {v}" for k, v in summary["sounds"].items()) or "none"),
        ("speed", f"{_fmt(speed.get('x_realtime'), 1)} x real time" + (" (paced as live)" if speed.get("realtime") else "")),
    ]
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>walkaid replay</title>",
        "<style>body{font-family:sans-serif;max-width:1200px;margin:1em auto;padding:0 1em}"
        "table{border-collapse:collapse;margin:.5em 0}th,td{border:1px solid #ccc;padding:3px 8px;text-align:left}"
        "th{background:#f3f3f3}.bad{color:#b00}.partial{background:#fee;border:1px solid #b00;padding:.5em}"
        ".event img{margin:2px;border:1px solid #999}</style></head><body>",
        f"<h1>walkaid replay: {html.escape(Path(summary['input']).name)}</h1>",
    ]
    if summary.get("partial"):
        parts.append(f"<p class='partial'><b>Partial replay</b>: {html.escape(str(summary.get('reason')))}</p>")
    parts.append(f"<table>{_rows(overview)}</table>")
    parts.append("<p><img src='timeline.png' alt='p(t) with the ground-truth unsafe spans shaded' style='max-width:100%'></p>")
    if metrics.get("hazards_scored") is not None:
        d = metrics["definitions"]
        columns = [("this model", metrics)] + [(REFERENCES[k], m) for k, m in (summary.get("references") or {}).items()]

        def row(title: str, cell) -> str:
            return f"<tr><th>{html.escape(title)}</th>" + "".join(f"<td>{html.escape(cell(m))}</td>" for _, m in columns) + "</tr>"

        scores = [
            "<tr><th></th>" + "".join(f"<th>{html.escape(name)}</th>" for name, _ in columns) + "</tr>",
            row(f"hazards warned in time ({d['lead_s']:g} s before 1 m)", lambda m: f"{m['hazards_warned']} of {m['hazards_scored']}"),
            row("walls met head-on, warned in time", lambda m: f"{m['walls_warned']} of {m['walls_scored']}"),
            row("median lead (hazards)", lambda m: _fmt(m["lead_s_median"], 1, " s")),
            row(f"false alarms in {metrics['clear_walking_min']:.1f} min of clear walking (per 10 min)",
                lambda m: f"{m['false_alarms']} ({_fmt(m['false_alarms_per_10min'], 1)})"),
            row("clear walking spent UNSAFE", lambda m: _percent(m["clear_time_unsafe_fraction"])),
            row(f"per-frame balanced accuracy (outside ±{d['ambiguous_band_m']:g} m of the horizon)",
                lambda m: _fmt(m["per_frame"]["balanced_accuracy"], 3)),
        ]
        parts.append("<h2>Summary</h2><p>Beside the model: a perfect aid (the walk's truth as p: a simulated walk's "
                     "truth.csv, or the caregiver's hazards.csv) and the two "
                     "trivial ones, through the same hysteresis and scored by the same definitions.</p><table>"
                     + "".join(scores) + "</table>")
        rows = ["<tr><th>what</th><th>type</th><th>in the way since (s)</th><th>1 m line at (s)</th>"
                "<th>warned in time</th><th>lead (s)</th></tr>"]
        for e in metrics["encounters"]:
            cls = "" if e["warned"] else " class='bad'"
            rows.append(
                f"<tr{cls}><td>{html.escape(e['hazard_id'])}</td><td>{html.escape(e['hazard_type'])}</td>"
                f"<td>{e['blocked_since_t_s']:.1f}</td><td>{e['crossing_t_s']:.1f}</td>"
                f"<td>{'yes' if e['warned'] else 'MISSED'}</td><td>{_fmt(e['lead_s'], 1)}</td></tr>")
        parts.append("<h2>Encounters</h2><table>" + "".join(rows) + "</table>")
        sudden = len(metrics.get("sudden", []))
        parts.append(
            f"<p>Definitions (walkaid/replay/metrics.py): the way is blocked when something is in the walking corridor "
            f"within the {d['horizon_m']:g} m horizon. An encounter is the walker crossing the {d['critical_m']:g} m line "
            f"of what is in its way; it was warned in time when the aid was UNSAFE {d['lead_s']:g} s before that; the lead "
            f"runs from the start of that UNSAFE span, or from when the hazard came into the way if the aid was UNSAFE before "
            f"that. Not scored: {sudden} sudden encounter(s), in the way for less than "
            f"{d['min_approach_s']:g} s before the line. Clear walking: nothing in the corridor within "
            f"{d['horizon_m'] + d['clear_margin_m']:g} m for {d['clear_grace_s']:.3g} s; a false alarm is each unbroken "
            "spell of UNSAFE during clear walking, however the alarm began.</p>")
    elif metrics.get("per_frame"):
        columns = [("model", metrics)] + [(REFERENCES[k], summary["references"][k]) for k in REFERENCES
                                          if k in (summary.get("references") or {})]
        head = "<tr><th></th>" + "".join(f"<th>{html.escape(title)}</th>" for title, _ in columns) + "</tr>"

        def row(label: str, value) -> str:
            return f"<tr><th>{html.escape(label)}</th>" + "".join(
                f"<td>{html.escape(value(m['per_frame']))}</td>" for _, m in columns) + "</tr>"

        score, what = _hand_label_score(metrics["per_frame"])
        if not metrics["per_frame"]["frames"]:
            parts.append(f"<h2>Summary (hand labels)</h2><p>Not scored: none of the {metrics.get('labelled_without_p', 0)} "
                         "labelled frames had a p (a fault or a model error).</p>")
        else:
            parts.append(f"<h2>Summary (hand labels, {metrics['per_frame']['frames']} labelled frames)</h2><p>Beside the model, "
                         "on the same frames: the labels themselves and the two constant answers.</p><table>" + head + "".join([
                             row(f"per-frame {what} (p ≥ 0.5)", lambda pf: _fmt(score(pf), 3)),
                             row("per-frame accuracy / precision", lambda pf: f"{_fmt(pf['accuracy'], 3)} / {_fmt(pf['precision'], 3)}"),
                         ]) + "</table>")
            if metrics.get("labelled_without_p"):
                parts.append(f"<p>{html.escape(_without_p(metrics['labelled_without_p']))}.</p>")
            if not np.isfinite(metrics["per_frame"]["balanced_accuracy"]):
                parts.append(f"<p><b>Note:</b> {html.escape(ONE_CLASS_NOTE)}.</p>")
    else:
        parts.append("<p>No ground truth in this input: the timeline shows what the aid did, not whether it was right. "
                     "To score it, write down what was in the way in a hazards.csv beside the walk (README: \"Checking "
                     "and tuning on the wearer's own walks\").</p>")
    for kind, title in (("missed", "Missed hazards and walls"), ("false alarm", "False alarms"),
                        ("fault", "Faults (the wearer heard the fault sound: do not rely on the aid)")):
        shown = [e for e in events if e["kind"] == kind]
        if not shown:
            continue
        parts.append(f"<h2>{title}</h2>")
        for e in shown:
            images = "".join(f"<img src='{html.escape(f)}' width='{THUMB_WIDTH_PX}'>" for f in e.get("files", []))
            parts.append(f"<div class='event'><p><b>{e['t_s']:.1f} s</b>: {html.escape(e['text'])}</p>{images}</div>")
    links = " · ".join(f"<a href='{n}'>{n}</a>" for n in files)
    parts.append(f"<h2>Files</h2><p>{links}</p></body></html>\n")
    return "\n".join(parts)


def write_report(out: Path, summary: dict[str, Any], arrays: dict[str, np.ndarray], truth: np.ndarray | None) -> Path:
    """timeline.png, thumbnails and report.html in ``out``; returns the report's path."""
    plot_timeline(out / "timeline.png", arrays, truth if (summary.get("metrics") or {}).get("hazards_scored") is not None else None, summary)
    events = _thumbnail_requests(arrays, summary.get("metrics") or {})
    try:
        write_thumbnails(out, events)
    except Exception as exc:  # thumbnails are a convenience: the report stands without them
        log.warning("no thumbnails: %s", exc)
    path = out / "report.html"
    written = tuple(n for n in LINKED_FILES if n == "summary.json" or (out / n).exists())  # summary.json comes next
    path.write_text(render_html(summary, events, written), encoding="utf-8")
    return path


def _because(e: dict[str, Any]) -> str:
    """Why an encounter was missed, in parentheses ("" when the benchmark did not say)."""
    return f" ({MISSED_TEXT[e['missed_because']]})" if e.get("missed_because") in MISSED_TEXT else ""


ONE_CLASS_NOTE = ("the scored labels hold one class only, so a constant answer scores as well as the labels do: this "
                  "says how often the model agrees, not whether it tells the two apart; label frames of both to judge it")


def _without_p(count: int) -> str:
    return f"{count} more labelled frames had no p (a fault or a model error) and are not scored in any row"


def _hand_label_score(pf: dict[str, Any]):
    """The score of a hand-labelled walk: balanced accuracy, or, when the labels hold one class only (it is then
    undefined), the recall of that class, named so."""
    if np.isfinite(pf["balanced_accuracy"]):
        return (lambda x: x["balanced_accuracy"]), "balanced accuracy"
    if pf["traversable_frames"]:
        return (lambda x: x["traversable_recall"]), "recall of traversable (the scored labels are all traversable)"
    return (lambda x: x["blocked_recall"]), "recall of blocked (the scored labels are all blocked)"


def _missed_line(e: dict[str, Any]) -> str:
    return f"  missed {e['hazard_type']} {e['hazard_id']} at {e['crossing_t_s']:.1f} s{_because(e)}"


def sudden_lines(metrics: dict, truth_source: str | None) -> list[str]:
    """The encounters not scored because they came into the way too late for any warning, named: a caregiver
    who noted a start late would otherwise lose the hazard from the score without a word."""
    sudden = metrics.get("sudden") or []
    if not sudden:
        return []
    d = metrics["definitions"]
    names = ", ".join(f"{e['hazard_id']} ({e['blocked_since_t_s']:.1f}-{e['crossing_t_s']:.1f} s)" for e in sudden[:8])
    hint = (f"; in a hazards.csv, start a span when the thing came into the way, about {d['horizon_m']:g} m ahead"
            if truth_source == "caregiver" else "")
    return [f"not scored: {len(sudden)} in the way less than {d['min_approach_s']:g} s before the {d['critical_m']:g} m line, "
            f"too late for any warning: {names}{' ...' if len(sudden) > 8 else ''}{hint}"]


def console_summary(summary: dict, out_dir) -> str:
    """A few lines for the console: what the aid did, how well, how fast, where the report is."""
    lines = []
    m = summary.get("metrics") or {}
    seconds = summary["ticks"] / summary["inference_hz"]
    lines.append(f"replayed {summary['ticks']} ticks ({seconds:.0f} s of walk) from {summary['input']}")
    if m.get("hazards_scored") is not None:
        d = m["definitions"]
        leads = [e["lead_s"] for e in m["encounters"] if e["warned"] and not e["wall"]]
        lead_text = ", ".join(f"{t:.1f}" for t in leads[:12]) + (" ..." if len(leads) > 12 else "")
        lines.append(f"hazards warned in time ({d['lead_s']:g} s before 1 m): {m['hazards_warned']} of {m['hazards_scored']}"
                     + (f" (lead times s: {lead_text})" if leads else ""))
        missed = missed_encounters(m)
        lines += [_missed_line(e) for e in missed if not e["wall"]][:5]
        lines.append(f"walls met head-on, warned in time: {m['walls_warned']} of {m['walls_scored']}")
        lines += [_missed_line(e) for e in missed if e["wall"]][:5]
        lines += sudden_lines(m, summary.get("truth_source"))
        rate, unsafe = m["false_alarms_per_10min"], m["clear_time_unsafe_fraction"]
        lines.append(f"false alarms: {m['false_alarms']} in {m['clear_walking_min']:.1f} min of clear walking"
                     + (f" ({rate:.1f} per 10 min, UNSAFE {100 * unsafe:.0f}% of that time)" if rate is not None else ""))
        references = summary.get("references") or {}
        if references:
            lines.append("beside it, on the same walk and definitions:")
        for key, r in references.items():
            fa, u = r["false_alarms_per_10min"], r["clear_time_unsafe_fraction"]
            lead = f", median lead {r['lead_s_median']:.1f} s" if r.get("lead_s_median") is not None else ""
            lines.append(f"  {REFERENCES[key]}: {r['hazards_warned']} of {r['hazards_scored']} warned{lead}, walls "
                         f"{r['walls_warned']} of {r['walls_scored']}, " + (f"{fa:.1f} false alarms per 10 min, UNSAFE "
                         f"{100 * u:.0f}% of clear walking" if fa is not None else "no clear walking"))
    elif m.get("per_frame"):
        pf, references = m["per_frame"], summary.get("references") or {}
        score, what = _hand_label_score(pf)
        without = m.get("labelled_without_p") or 0
        if not pf["frames"]:
            lines.append(f"hand labels not scored: none of the {without} labelled frames had a p (a fault or a model error)")
        else:
            lines.append(f"per-frame {what} against {pf['frames']} hand labels: {score(pf):.3f} (accuracy {pf['accuracy']:.3f})"
                         + (f"; {_without_p(without)}" if without else ""))
            lines.append("beside it, on the same frames:")
            lines += [f"  {REFERENCES[k]}: {score(references[k]['per_frame']):.3f} (accuracy "
                      f"{references[k]['per_frame']['accuracy']:.3f})" for k in REFERENCES if k in references]
            if not np.isfinite(pf["balanced_accuracy"]):
                lines.append(f"NOTE: {ONE_CLASS_NOTE}")
    elif summary.get("kind") == "walk":  # a tester would otherwise take the silence for a clean score
        lines.append("warnings not scored: the walk has no truth.csv or hazards.csv, and no hand-labelled frame was "
                     "replayed (a hazards.csv of start_s,end_s,what lets replay score them)")
    else:
        what = {"video": "a video", "images": "an image folder"}.get(summary.get("kind"), "this input")
        lines.append(f"warnings not scored: {what} carries no truth (record a walk with `walkaid run --record` and give "
                     "it a hazards.csv to score them)")
    speed = summary.get("speed") or {}
    if speed.get("x_realtime"):
        lines.append(f"speed: {speed['x_realtime']:.1f}x real time")
    if summary.get("partial"):
        lines.append(f"PARTIAL: {summary['reason']}")
    report = Path(out_dir) / "report.html"
    if report.exists():
        lines.append(f"report: {report}")
    return "\n".join(lines)
