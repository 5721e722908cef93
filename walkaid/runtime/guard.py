"""The guard between the loop and the sound output: a lost, hung or slow device is a fault, never a hang.

:class:`GuardedSink` is what the live loop plays through: every device call (open, play, the
health check, close) runs on a worker thread, and a call that takes longer than
``stall_after_s`` (a device that stopped taking samples) or fails is a lost device. The loop
never waits for the device: it reads :attr:`GuardedSink.problem` each tick (a fault), the
guard logs the event, abandons the stuck thread and reopens the audible chain
(:func:`walkaid.runtime.audio.audible_chain`) with backoff. :class:`LateStarts` tells when a
device that works keeps starting its sounds late. :func:`open_sink` builds the guard over the
backend ``audio.backend`` names (:mod:`walkaid.runtime.audio`); ``walkaid run`` refuses to start
when no audible backend opens, unless the recording backend was asked for by name.
"""

from __future__ import annotations

import atexit
from collections import deque
import logging
import math
import queue
import sys
import threading
import time
from typing import Any, Callable

import numpy as np

from walkaid.runtime.audio import AudioError, AudioSink, NullSink, RecordingSink, audible_chain, default_recording_path
from walkaid.runtime.scheduler import PRIORITY, Sound

log = logging.getLogger(__name__)


def _let_the_process_exit() -> None:
    """sounddevice's exit handler stops every open stream, and a stalled one never stops: with a
    device thread left behind, the interpreter would hang at exit. Without the handler it exits."""
    sounddevice = sys.modules.get("sounddevice")
    if sounddevice is not None and hasattr(sounddevice, "_exit_handler"):
        atexit.unregister(sounddevice._exit_handler)


class LateStarts:
    """Whether a sound output keeps starting its sounds late (a pure state machine fed with lateness).

    Call :meth:`update` once per sound with how long after it was asked for its play call had
    returned (by then it has started). ``late_of`` of the last ``window`` sounds later than
    ``late_s`` make the output slow; ``window`` sounds in a row on time end it (the loop's
    :class:`~walkaid.runtime.faults.FaultDebounce` then holds the fault for ``recover_after_s``,
    as for a stall). Ending it takes more than starting it on purpose: a device late for three
    sounds in four, with one on time between, is still slow, and "recovered" would be a lie. A
    device just under the stall limit is never lost, yet the warnings it plays come late: the
    wearer is told, through the same fault.
    """

    def __init__(self, late_s: float, late_of: int = 3, window: int = 4):
        if not 1 <= late_of <= window:
            raise ValueError(f"need 1 <= late_of ({late_of}) <= window ({window})")
        self.late_s = late_s
        self.late_of = late_of
        self._recent_s: deque[float] = deque(maxlen=window)  # how late the last ``window`` sounds started
        self.problem: str | None = None

    def update(self, late_s: float) -> str | None:
        """The problem ("sound output slow: ...") after a sound that started ``late_s`` late, or None."""
        self._recent_s.append(late_s)
        late = [s for s in self._recent_s if s > self.late_s]
        if self.problem is None and len(late) >= self.late_of:
            self.problem = (f"sound output slow: {len(late)} of the last {len(self._recent_s)} sounds started over "
                            f"{self.late_s:g} s late (up to {math.ceil(max(late) * 100 - 1e-9) / 100:.2f} s)")  # rounded up: never "0.50" for 0.503
        elif self.problem is not None and not late and len(self._recent_s) == self._recent_s.maxlen:
            self.problem = None
        return self.problem


class GuardedSink:
    """Plays through a backend on a worker thread, so a hung or lost device never blocks the loop.

    ``open_backend()`` returns a working sink or raises AudioError (:func:`~walkaid.runtime.audio.audible_chain`).
    ``play`` only queues the sound. The worker opens the backend, plays, and between sounds
    calls the backend's ``check()`` (if it has one) every ``check_every_s``. A supervisor
    thread watches the worker: a call that runs longer than ``stall_after_s`` is a stall. A
    stall or a failure sets :attr:`problem` (the loop reports it as a fault; a loss that healed
    before the loop looked is still reported once), calls
    ``on_event`` (the event log) and hands the device to a fresh worker, which reopens the
    chain, waiting ``reopen_min_s`` doubling up to ``reopen_max_s`` between failed attempts.
    A stuck worker is abandoned (a daemon thread); what is queued meanwhile is not lost: the
    most important sound still current plays as soon as a device opens again. A device slower than
    the loop (each call just under ``stall_after_s``) does not build a backlog: a sound that waited
    over ``LATE_S`` gives way to the most important one waiting (by the scheduler's ``PRIORITY``; of
    equals the newest, which is what the scheduler wants heard now), so a late fault or "stop" is
    never dropped for a later status or alive tick. A device that keeps up plays every sound in turn.
    A device that keeps starting sounds late (``LATE_OF`` of the last ``LATE_WINDOW`` over ``LATE_S``
    after ``play``, however long each call: just under ``stall_after_s`` is no stall) sets
    :attr:`problem` to "sound output slow: ..." (:class:`LateStarts`) until ``LATE_WINDOW`` sounds in
    a row start on time: the loop reports it as a fault, as a lost one.
    """

    QUEUE_SOUNDS = 16
    STALE_S = 2.0  # a sound queued longer than this while no device worked is not played late
    LATE_S = 0.5  # a sound that waited longer for a slow device gives way to the most important one waiting
    LATE_OF, LATE_WINDOW = 3, 4  # 3 of the last 4 sounds started over LATE_S late: the output is slow (a fault);
    # 4 in a row on time: it is not
    HEALTHY_S = 10.0  # a device that worked this long and then fails is reopened without waiting
    OPEN_S = 4.0  # opening may take longer than a call to an open device (a player's probe, a sound server)

    def __init__(self, open_backend: Callable[[], AudioSink], *, stall_after_s: float = 0.5, reopen_min_s: float = 0.5,
                 reopen_max_s: float = 5.0, check_every_s: float = 0.1, on_event: Callable[[dict], None] | None = None):
        self._open_backend = open_backend
        self.stall_after_s = stall_after_s
        self.reopen_min_s = reopen_min_s
        self.reopen_max_s = reopen_max_s
        self.check_every_s = check_every_s
        self.on_event = on_event
        self.name = "none yet"
        self._problem: str | None = "the sound output is not open yet"
        self._unread_loss: str | None = None  # the last loss, until the loop has read :attr:`problem`
        self.stalls = self.failures = self.opens = 0
        self.late_starts = 0  # sounds that started over LATE_S after they were asked for
        self._late = LateStarts(self.LATE_S, self.LATE_OF, self.LATE_WINDOW)
        self._left_behind: list[threading.Thread] = []
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._opened = threading.Event()
        self._generation = 0
        self._queue: queue.Queue = queue.Queue(self.QUEUE_SOUNDS)
        self._busy: tuple[int, float, str] | None = None  # (generation, since monotonic, what) of the call running
        self._next_open_s = 0.0
        self._opened_at_s = float("-inf")
        self._backoff_s = reopen_min_s
        self._worker: threading.Thread | None = None
        self._supervisor = threading.Thread(target=self._supervise, name="walkaid-audio-supervisor", daemon=True)

    @property
    def problem(self) -> str | None:
        """Why there is no working sound output, or None. The loop reads this once a tick: a loss
        that healed since the previous read (a reopen faster than a tick) is returned this once,
        so no fault goes unreported. A device that works but keeps starting sounds late is "sound output
        slow: ..." (:class:`LateStarts`)."""
        with self._lock:
            current, missed, self._unread_loss = self._problem, self._unread_loss, None
            slow = self._late.problem
        return current or missed or slow

    # -- the loop's side: nothing here waits for the device

    def start(self, timeout_s: float = 5.0) -> "GuardedSink":
        """Open the first backend; AudioError if none opens within ``timeout_s`` (start-up refusal)."""
        self._start_worker()
        self._supervisor.start()
        deadline = time.monotonic() + timeout_s
        while not self._opened.wait(0.05):
            if self.failures or self.stalls or time.monotonic() > deadline:
                problem = self.problem if self.failures or self.stalls else f"opening the sound output took over {timeout_s:g} s"
                self.close(timeout_s=0.5)
                raise AudioError(problem.removeprefix("sound output lost: "))
        return self

    def play(self, samples: np.ndarray, at_s: float, sound: Sound | None = None) -> None:
        self._put(("play", samples, at_s, time.monotonic(), sound))

    def _put(self, item: tuple) -> None:
        with self._lock:
            while True:
                try:
                    self._queue.put_nowait(item)
                    return
                except queue.Full:  # the device is gone for now: the oldest waiting sound goes
                    try:
                        self._queue.get_nowait()
                    except queue.Empty:
                        pass

    def close(self, at_s: float | None = None, timeout_s: float = 2.0) -> None:
        """Finish what is queued and let go of the device, waiting at most ``timeout_s``."""
        if self._closing.is_set():
            return
        self._put(("close", at_s))
        self._closing.set()  # a worker waiting to reopen stops; one with a device closes it first
        worker = self._worker
        if worker is not None:
            worker.join(timeout_s)
        if worker is not None and worker.is_alive():
            self._left_behind.append(worker)
            _let_the_process_exit()
            log.error("the sound output (%s) did not close within %.1f s: left behind", self.name, timeout_s)
        if self._supervisor.is_alive():
            self._supervisor.join(1.0)

    @property
    def stuck(self) -> bool:
        """A device call never returned (its thread was left behind): the process should not wait for it at exit."""
        return any(thread.is_alive() for thread in self._left_behind)

    # -- worker and supervisor

    def _event(self, kind: str, **fields: Any) -> None:
        if self.on_event is not None:
            try:
                self.on_event({"event": kind, **fields})
            except Exception:  # the log must not take the audio down with it
                log.exception("audio event not logged")

    def _start_worker(self) -> None:
        with self._lock:
            self._generation += 1
            self._worker = threading.Thread(target=self._work, args=(self._generation,),
                                            name=f"walkaid-audio-{self._generation}", daemon=True)
            self._worker.start()

    def _call(self, generation: int, what: str, function: Callable, *args):
        marker = self._busy = (generation, time.monotonic(), what)
        try:
            return function(*args)
        finally:
            if self._busy is marker:
                self._busy = None

    def _lost(self, generation: int, reason: str, kind: str) -> bool:
        """Record a lost device (failed, stalled, or a reopen that failed); False if ``generation`` was replaced.

        A device that had worked for ``HEALTHY_S`` is reopened at once; one that keeps failing
        waits ``reopen_min_s``, doubling up to ``reopen_max_s``, so a broken device is not
        hammered (nor a stuck thread left behind on every tick).
        """
        with self._lock:
            if generation != self._generation:
                return False
            self._problem = self._unread_loss = f"sound output lost: {reason}"
            now_s = time.monotonic()
            if kind != "reopen_failed" and now_s - self._opened_at_s > self.HEALTHY_S:
                self._backoff_s = self.reopen_min_s
                self._next_open_s = now_s
            else:
                self._next_open_s = now_s + self._backoff_s
                self._backoff_s = min(self.reopen_max_s, 2 * self._backoff_s)
        # before any device opened, start() refuses with this reason in one line: no log line beside it
        (log.error if self.opens else log.debug)("sound output (%s): %s", self.name, reason)
        self._event("audio_" + kind, backend=self.name, reason=reason)
        return True

    def _work(self, generation: int) -> None:
        sink: AudioSink | None = None
        requests = self._queue
        while generation == self._generation:
            if sink is None:
                if self._closing.wait(max(0.0, self._next_open_s - time.monotonic())):
                    return
                try:
                    sink = self._call(generation, "open", self._open_backend)
                except Exception as exc:
                    self._lost(generation, str(exc), "reopen_failed")
                    self.failures += 1  # after _lost: start() reads problem as soon as this is non-zero
                    continue
                if generation != self._generation:  # opened too late: a fresh worker has taken over
                    self._quiet_close(sink)
                    return
                try:
                    self._opened_with(sink, requests)
                except Exception as exc:  # never a dead worker: a device that cannot be set up is a lost one
                    self._lost(generation, f"setting up {getattr(sink, 'name', 'the device')} failed: {exc}", "failed")
                    self.failures += 1
                    self._quiet_close(sink)
                    sink = None
                    continue
            try:
                request = requests.get(timeout=self.check_every_s)
            except queue.Empty:
                if self._closing.is_set():
                    break
                request = None
            try:
                if request is None:
                    check = getattr(sink, "check", None)
                    if check is not None:
                        self._call(generation, "check", check)
                elif request[0] == "play":
                    request = self._most_important_if_late(request, requests)
                    if request[0] == "play":
                        self._call(generation, "play", sink.play, request[1], request[2])
                        # how late it started: after play(), or after this device opened (a reopened
                        # device is not late for what waited while none worked)
                        self._started_late(generation, time.monotonic() - max(request[3], self._opened_at_s))
                if self._problem is not None and generation == self._generation:
                    self._problem = None  # a reopened device counts as back once a call has gone through
                if request is not None and request[0] == "close":  # close: complete the recording up to the given time
                    self._call(generation, "close", sink.close, request[1])
                    return
            except Exception as exc:  # the device failed: close it here (the supervisor times that) and reopen
                self._lost(generation, str(exc), "failed")
                self.failures += 1
                self._call(generation, "close", self._quiet_close, sink)
                sink = None
        if sink is not None:
            self._quiet_close(sink)

    def _started_late(self, generation: int, late_s: float) -> None:
        """Count a sound that started ``late_s`` after ``play``; log when the output turns slow or is on time again.
        A stalled call that returned after all (an older ``generation``) counts for no device."""
        with self._lock:
            if generation != self._generation:
                return
            was = self._late.problem
            problem = self._late.update(late_s)
            if late_s > self.LATE_S:
                self.late_starts += 1
        if problem is not None and was is None:
            log.error("sound output (%s): %s", self.name, problem.removeprefix("sound output slow: "))
            self._event("audio_slow", backend=self.name, late_s=round(late_s, 3))
        elif problem is None and was is not None:
            log.info("sound output (%s): sounds start on time again", self.name)
            self._event("audio_on_time", backend=self.name, late_s=round(late_s, 3))

    def _opened_with(self, sink: AudioSink, requests: queue.Queue) -> None:
        first = self.opens == 0
        self.opens += 1
        with self._lock:
            self._late = LateStarts(self.LATE_S, self.LATE_OF, self.LATE_WINDOW)  # a new device: its own lateness
        self.name = sink.name
        if first:  # a reopened one stays "lost" until a call to it has gone through
            self._problem = None
        self._opened_at_s = time.monotonic()
        log.info("sound output: %s%s", sink.name, "" if first else " (reopened)")
        self._event("audio_open" if first else "audio_reopened", backend=sink.name)
        self._opened.set()  # after the event: whoever start() returns to finds "audio_open" already logged
        # (so an event log slower than start()'s timeout_s makes start() refuse a device that did open)
        if first:
            return
        with self._lock:  # sounds queued while no device worked: only the most important still current
            waiting = self._drain(requests)
            now_s = time.monotonic()
            current = [item for item in waiting if item[0] == "play" and now_s - item[3] < self.STALE_S]
            if current:
                requests.put_nowait(_most_important(current))
            for item in waiting:
                if item[0] != "play":
                    requests.put_nowait(item)

    def _most_important_if_late(self, request: tuple, requests: queue.Queue) -> tuple:
        """``request``, or when it waited over ``LATE_S`` the most important of it and the sounds waiting
        behind it (:func:`_most_important`: a backlog played in turn would make every warning later);
        the skipped ones are logged."""
        if time.monotonic() - request[3] <= self.LATE_S:
            return request
        with self._lock:
            waiting = self._drain(requests)
            plays = [item for item in waiting if item[0] == "play"]
            for item in waiting:
                if item[0] != "play":
                    requests.put_nowait(item)
        if not plays:
            return request
        chosen = _most_important([request, *plays])
        log.warning("sound output (%s) is behind: %d late sound(s) skipped, the most important (%s) plays", self.name,
                    len(plays), chosen[4].value if chosen[4] is not None else "unnamed")
        self._event("audio_behind", backend=self.name, skipped=len(plays))
        return chosen

    @staticmethod
    def _drain(requests: queue.Queue) -> list[tuple]:
        """Everything waiting in ``requests``, oldest first (the caller holds the lock and puts back what stays)."""
        waiting = []
        while True:
            try:
                waiting.append(requests.get_nowait())
            except queue.Empty:
                return waiting

    @staticmethod
    def _quiet_close(sink: AudioSink, at_s: float | None = None) -> None:
        try:
            sink.close(at_s)
        except Exception as exc:  # closing a dead device must not mask the failure
            log.debug("closing the sound output: %s", exc)

    def _supervise(self) -> None:
        while not self._closing.wait(min(0.05, self.stall_after_s / 4)):
            busy = self._busy
            if busy is None:
                continue
            generation, since_s, what = busy
            stuck_s = time.monotonic() - since_s
            if stuck_s > (self.OPEN_S if what == "open" else self.stall_after_s) and self._lost(
                generation, f"the device's {what} call has not returned for {stuck_s:.1f} s (stalled)",
                "reopen_failed" if what == "open" else "stall",
            ):
                self.stalls += 1
                self._left_behind.append(self._worker)
                _let_the_process_exit()
                self._start_worker()


def _most_important(plays: list[tuple]) -> tuple:
    """The play request to keep of ``plays`` (oldest first): the highest :data:`~walkaid.runtime.scheduler.PRIORITY`
    (fault > hazard and urgent > ready and recovered > alive), the newest of equals. A sound whose kind
    was not given ranks with the fault: nothing unnamed is dropped for a tick."""
    top = max(PRIORITY.values())
    return max(reversed(plays), key=lambda item: PRIORITY.get(item[4], top))


def open_sink(audio_config, origin_s: float | None = None, *, on_event: Callable[[dict], None] | None = None,
              timeout_s: float = 5.0, wrap_backend: Callable[[AudioSink], AudioSink] | None = None) -> GuardedSink:
    """The started sink for ``audio.backend``; AudioError when it cannot open (``walkaid run`` refuses).

    ``auto`` and the audible names open the audible chain; ``recording`` writes
    ``audio.recording_path`` (default :func:`default_recording_path`) and ``none`` discards.
    ``wrap_backend`` wraps each backend opened (``walkaid bench live`` times when sounds start).
    """
    backend = audio_config.backend
    if backend == "recording":
        path = audio_config.recording_path or default_recording_path()
        log.warning("audio.backend is recording: the warnings are written to %s, not played", path)
        open_backend: Callable[[], AudioSink] = lambda: RecordingSink(path, audio_config.sample_rate_hz, origin_s)  # noqa: E731
    elif backend == "none":
        log.warning("audio.backend is none: warnings are not played")
        open_backend = NullSink
    else:
        open_backend = audible_chain(audio_config, None if backend == "auto" else backend)
    if wrap_backend is not None:
        unwrapped = open_backend
        open_backend = lambda: wrap_backend(unwrapped())  # noqa: E731
    sink = GuardedSink(open_backend, stall_after_s=audio_config.stall_after_s, reopen_min_s=audio_config.reopen_min_s,
                       reopen_max_s=audio_config.reopen_max_s, on_event=on_event)
    return sink.start(timeout_s)
