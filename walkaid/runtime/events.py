"""The event log: one JSON object per line, flushed per record, rotated by size.

Each line is complete when written (``write`` then ``flush``), so a crash loses at most the
line being written. At ``max_bytes`` the file is renamed to ``NAME.1`` (older ones shift up
to ``NAME.<backups>``, the oldest is dropped) and a new file begins. A disk error disables
the log with one line on the console; it never stops the warnings. With ``background`` (the
live aid) a writer thread does the writing, so storage that stalls (a full SD card, a network
home folder) never holds up the loop's warnings: lines wait in a bounded queue, and when it is
full they are dropped and counted, not waited for. Replay writes in the caller's thread, so its
log is complete and byte-identical when the replay returns.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
from pathlib import Path
from typing import Any

from walkaid.jsonsafe import json_safe

log = logging.getLogger(__name__)


def event_log_path(setting: str) -> Path:
    """``logging.event_log`` as a path: ``auto`` is the cache folder's walkaid-events.jsonl."""
    from walkaid.config import EVENT_LOG_AUTO
    from walkaid.resources import cache_dir

    return cache_dir() / "walkaid-events.jsonl" if setting == EVENT_LOG_AUTO else Path(setting)

def event_log_problem(path: Path) -> str | None:
    """Why ``path`` cannot be the event log (appended to, rotated away at ``max_bytes``), or None: a
    folder or another non-regular file (a device, a pipe), or an existing file walkaid did not write,
    which the log would corrupt and then rotate out of existence. walkaid's own log starts with one of
    its JSON records (``{"``, with its ``t_s``), perhaps cut short by a full disk, or is empty (NULs
    after a power cut)."""
    if path.is_dir():
        return "a folder, not a file"
    if path.exists() and not path.is_file():
        return "not a regular file (a device or a pipe); null turns the event log off"
    try:
        with open(path, "rb") as f:
            head = f.read(4096).lstrip(b"\0")
    except FileNotFoundError:
        return None
    except OSError as exc:
        return f"cannot read it: {exc.strerror}"
    if not head.strip() and path.stat().st_size <= 4096:
        return None
    first, newline, _ = head.partition(b"\n")
    if first.startswith(b'{"') and (b'"t_s":' in first or not newline):  # every record has t_s (cut short: perhaps not yet)
        return None
    return ("an existing file that is not a walkaid event log (it would be appended to, then rotated away): "
            "give a new file, move this one away, or null for none")


class EventLog:
    """Append JSON lines to ``path`` with size-based rotation (in a writer thread with ``background``)."""

    QUEUE_LINES = 2000  # about 10 minutes of ticks at 3 Hz waiting for slow storage

    def __init__(self, path: str | Path, max_bytes: int | None = 10_000_000, backups: int = 5, *, background: bool = False):
        """``max_bytes`` None: never rotated (a replay's log, which is one walk's whole record)."""
        self.path = Path(path)
        self.max_bytes = max_bytes
        self.backups = backups
        self.records = 0
        self.dropped = 0  # lines a full queue could not take (background only)
        self._lock = threading.Lock()  # the loop and the audio guard's threads both write
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "a", encoding="utf-8")
        self._size = self._file.tell()
        self._queue: queue.Queue | None = None
        self._writer: threading.Thread | None = None
        if background:
            self._queue = queue.Queue(self.QUEUE_LINES)
            self._writer = threading.Thread(target=self._write_queued, name="walkaid-event-log", daemon=True)
            self._writer.start()

    def write(self, record: dict[str, Any]) -> None:
        """Append one record (one line) and flush it to the OS (from any thread); with ``background``,
        hand it to the writer thread without waiting for the storage."""
        line = json.dumps(json_safe(record), separators=(",", ":"), allow_nan=False) + "\n"
        if self._queue is None:
            with self._lock:
                self._write(line)
            return
        try:
            self._queue.put_nowait(line)
        except queue.Full:
            self.dropped += 1
            if self.dropped == 1:
                log.error("event log %s is behind (slow storage?): lines are dropped; the warnings go on", self.path)

    def _write_queued(self) -> None:
        while (line := self._queue.get()) is not None:
            with self._lock:
                self._write(line)

    def _write(self, line: str) -> None:
        if self._file is None:
            return
        try:
            if self.max_bytes is not None and self._size and self._size + len(line) > self.max_bytes:
                self._rotate()
            self._file.write(line)
            self._file.flush()
            self._size += len(line.encode("utf-8"))
            self.records += 1
        except OSError as exc:
            log.error("event log %s stopped: %s", self.path, exc.strerror or exc)
            self._close()

    def _rotate(self) -> None:
        self._file.close()
        if self.backups == 0:
            self.path.unlink(missing_ok=True)
        else:
            for i in range(self.backups - 1, 0, -1):
                older = self.path.with_name(f"{self.path.name}.{i}")
                if older.exists():
                    os.replace(older, self.path.with_name(f"{self.path.name}.{i + 1}"))
            os.replace(self.path, self.path.with_name(f"{self.path.name}.1"))
        self._file = open(self.path, "a", encoding="utf-8")
        self._size = 0

    def close(self, timeout_s: float = 2.0) -> None:
        """Write what is queued and close, waiting at most ``timeout_s`` for storage that stalls."""
        if self._writer is not None and self._writer.is_alive():
            try:
                self._queue.put(None, timeout=timeout_s)
            except queue.Full:
                pass
            self._writer.join(timeout_s)
            if self._writer.is_alive():  # the storage stalls: the lines still queued (the stop record among them) are lost
                lost = sum(1 for item in list(self._queue.queue) if item is not None)
                self.dropped += lost
                log.error("event log %s: the storage did not finish within %.0f s: %d queued line(s) lost", self.path, timeout_s, lost)
        if self._lock.acquire(timeout=timeout_s):  # a writer stuck in the storage holds it: left to the exit
            try:
                self._close()
            finally:
                self._lock.release()

    def _close(self) -> None:
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass
            self._file = None


class EventLogger:
    """A loop observer writing one event per tick (``TickRecord.to_event``).

    ``timings=False`` and ``wall_clock=False`` leave out what differs run to run (replay
    wants byte-identical logs); the live aid keeps both.
    """

    def __init__(self, event_log: EventLog, *, timings: bool = True, wall_clock: bool = True):
        self.event_log = event_log
        self.timings = timings
        self.wall_clock = wall_clock

    def __call__(self, record) -> None:
        event = record.to_event(timings=self.timings)
        if self.wall_clock:
            import time

            event["wall_time"] = round(time.time(), 3)
        self.event_log.write(event)
