import json
from pathlib import Path

from walkaid.runtime.events import EventLog, EventLogger, event_log_problem

from .fakes import ScriptedModel, make_loop, stall


def lines(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_each_record_is_one_flushed_json_line(tmp_path):
    log = EventLog(tmp_path / "events.jsonl")
    log.write({"t_s": 1.0, "p": float("nan"), "state": "SAFE"})
    # readable before close: flushed per record
    assert lines(tmp_path / "events.jsonl") == [{"t_s": 1.0, "p": None, "state": "SAFE"}]
    log.close()


def test_rotates_by_size_and_keeps_the_backups(tmp_path):
    path = tmp_path / "events.jsonl"
    log = EventLog(path, max_bytes=10_000, backups=2)
    for i in range(1000):
        log.write({"i": i, "padding": "x" * 40})
    log.close()
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == ["events.jsonl", "events.jsonl.1", "events.jsonl.2"]
    assert all(p.stat().st_size <= 10_000 for p in tmp_path.iterdir())
    newest = lines(path)[-1]["i"]
    assert newest == 999
    kept = [r["i"] for name in ("events.jsonl.2", "events.jsonl.1", "events.jsonl") for r in lines(tmp_path / name)]
    assert kept == list(range(kept[0], 1000))  # contiguous: nothing lost between files


def test_a_crash_mid_line_loses_only_that_line(tmp_path):
    path = tmp_path / "events.jsonl"
    log = EventLog(path)
    for i in range(3):
        log.write({"i": i})
    with open(path, "a") as f:  # what a crash while writing leaves
        f.write('{"i": 3, "trunc')
    good = []
    for line in path.read_text().splitlines():
        try:
            good.append(json.loads(line)["i"])
        except json.JSONDecodeError:
            pass
    assert good == [0, 1, 2]
    log.close()


def test_appends_to_an_existing_log(tmp_path):
    path = tmp_path / "events.jsonl"
    EventLog(path).write({"run": 1})
    second = EventLog(path)
    second.write({"run": 2})
    second.close()
    assert [r["run"] for r in lines(path)] == [1, 2]


def test_logger_writes_one_event_per_tick_with_sound_state_and_timings(tmp_path):
    log = EventLog(tmp_path / "events.jsonl")
    loop, records, _ = make_loop(ScriptedModel([0.9, 0.1, 0.1]), observers=[EventLogger(log)])
    loop.start(3.0, 3)
    log.close()
    events = lines(tmp_path / "events.jsonl")
    assert [e["sound"] for e in events] == ["ready", "hazard", None]
    assert [e["state"] for e in events] == ["SAFE", "UNSAFE", "UNSAFE"]
    assert events[1]["p"] == 0.1 and set(events[0]["timings_ms"]) >= {"grab", "infer", "decide", "audio"}
    assert "wall_time" in events[0]


def test_deterministic_events_without_timings_or_wall_clock(tmp_path):
    texts = []
    for run in range(2):
        path = tmp_path / f"run{run}.jsonl"
        log = EventLog(path)
        loop, _, _ = make_loop(ScriptedModel([0.9, 0.1, 0.1]), observers=[EventLogger(log, timings=False, wall_clock=False)])
        loop.start(3.0, 3)
        log.close()
        texts.append(path.read_bytes())
    assert texts[0] == texts[1]


def test_a_disk_error_disables_the_log_without_raising(tmp_path, caplog):
    log = EventLog(tmp_path / "events.jsonl")

    class Full:
        def write(self, text):
            raise OSError(28, "No space left on device")

        def close(self):
            pass

    log._file = Full()
    log.write({"i": 1})
    log.write({"i": 2})  # no exception, no second error
    assert "No space left" in caplog.text and caplog.text.count("stopped") == 1


def test_the_live_log_never_waits_for_storage_that_stalls(tmp_path, monkeypatch):
    """Found by a helper: the loop wrote and flushed each tick's line itself, so a stalled disk held up
    the warnings until the watchdog said so. In the background the loop only queues the line."""
    import threading

    log = EventLog(tmp_path / "events.jsonl", background=True)
    storage_back = threading.Event()
    write = log._write

    def stalled(line):
        storage_back.wait(30)
        write(line)

    monkeypatch.setattr(log, "_write", stalled)
    for i in range(log.QUEUE_LINES + 5):  # the first is stuck in the storage, then the queue fills
        log.write({"tick": i})
    assert not storage_back.is_set() and log.dropped >= 4  # write returned each time: nothing waited
    storage_back.set()
    log.close()
    lines = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert lines[0] == {"tick": 0} and len(lines) == log.QUEUE_LINES + 5 - log.dropped  # all that was taken, in order
    assert [e["tick"] for e in lines] == sorted(e["tick"] for e in lines)


def test_storage_that_stalls_at_the_close_is_said_and_counted(tmp_path, monkeypatch, caplog):
    """Found by a fault-injection audit: the lines still queued (the stop record among them) vanished without a word."""
    gate = stall(monkeypatch, EventLog, "_write")
    log = EventLog(tmp_path / "events.jsonl", background=True)
    for i in range(5):
        log.write({"n": i})
    try:
        log.close(timeout_s=0.3)
        assert log.dropped == 4  # one in the writer's hands
        assert any("4 queued line(s) lost" in r.getMessage() for r in caplog.records if r.levelname == "ERROR")
    finally:
        gate.set()


def test_only_a_new_file_or_walkaids_own_log_is_taken_as_the_event_log(tmp_path):
    """Found by an audit: event_log naming the config file itself (or a person's notes) appended JSON lines to
    it, and with a small max_bytes the rotation deleted the original."""
    log = tmp_path / "events.jsonl"
    assert event_log_problem(log) is None  # new
    EventLog(log).write({"event": "start", "t_s": 0.0})
    assert event_log_problem(log) is None  # walkaid's own: appended to
    log.write_text("")
    assert event_log_problem(log) is None
    notes = tmp_path / "home.yaml"
    notes.write_text("audio:\n  backend: recording\n")
    assert "not a walkaid event log" in event_log_problem(notes)
    (tmp_path / "other.jsonl").write_text('{"name": "someone else\'s JSON lines"}\n')
    assert "not a walkaid event log" in event_log_problem(tmp_path / "other.jsonl")
    assert event_log_problem(tmp_path) == "a folder, not a file"
    # found by a review: a blank first line let a person's file through; walkaid's own log cut short by a full
    # disk, or NULs after a power cut, was refused, so the aid would not start
    (tmp_path / "notes.txt").write_text("\naudio:\n  backend: recording\n")
    assert "not a walkaid event log" in event_log_problem(tmp_path / "notes.txt")
    (tmp_path / "cut.jsonl").write_bytes(b'{"event":"start","t_s":0.0,"hyst')
    (tmp_path / "nul.jsonl").write_bytes(bytes(4096))
    (tmp_path / "nul-then-log.jsonl").write_bytes(bytes(100) + b'{"event":"tick","t_s":1.0}\n')
    assert all(event_log_problem(tmp_path / n) is None for n in ("cut.jsonl", "nul.jsonl", "nul-then-log.jsonl"))
    assert "not a regular file" in event_log_problem(Path("/dev/null"))  # was read: /dev/stdout hung config check
