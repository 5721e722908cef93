"""SIGINT and SIGTERM while the loop runs: stop after the current tick, never mid-operation.

A signal handler that raises lands wherever the main thread happens to be, including inside a
``with lock:`` of a queue that a writer thread waits on; the cleanup then waits on that lock
for ever (CPython cannot make ``with`` atomic against asynchronous exceptions). So while the
loop runs, the first signal only asks it to stop, and the command finishes its outputs from
a known point. The handler itself takes no lock and writes nothing: the main thread may be
holding the loop's stop-event lock or be half-way through a write to stderr when the signal
lands, so a helper thread logs and calls ``loop.stop()``.

Before the loop runs (start-up) a signal raises :class:`~walkaid.errors.Interrupted`: start-up
is abandoned at once. A handler that runs inside a finaliser (a ``__del__``, a weakref callback:
the garbage collector picks the moment) has its exception printed and dropped by CPython, and
start-up would carry on, blocked in a camera open for up to ``camera.open_timeout_s``; so the
signal is sent again every ``RESEND_S`` until start-up says it heard it (:meth:`Signals.heard`,
or :meth:`Signals.restore`). Inside :meth:`Signals.deferred` (loading the model: importing torch
and its C++ initialisation, where an exception can abort the process) a first signal is only
recorded, and raises when the block ends. After a first signal, a second Ctrl-C raises (a
person insisting) while a repeated SIGTERM is ignored (a supervisor repeating itself; the
outputs are being finished, and SIGKILL is the hard stop). ``walkaid run`` and ``walkaid
replay`` both use it.

A signal the process was started ignoring stays ignored (:func:`catch`, which every handler in
walkaid goes through): a shell starts a background job (``walkaid run &``) with SIGINT ignored,
so that a Ctrl-C meant for the foreground command does not stop the aid too.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

from walkaid.errors import Interrupted

log = logging.getLogger(__name__)

RESEND_S = 1.0  # a start-up Interrupted not yet heard is raised again this often
CLOSE_DOWN_S = 10.0  # the most a stuck run's close-down may take before the exit


def catch(sig: int, handler) -> object:
    """``signal.signal(sig, handler)``, unless ``sig`` is ignored (SIG_IGN, as the process was started
    or as a pool worker set it): then it stays ignored. The previous handler, for restoring."""
    previous = signal.getsignal(sig)
    if previous == signal.SIG_IGN:
        return previous
    return signal.signal(sig, handler)


class Signals:
    """Install in the main thread (``install()``, or ``with Signals() as signals:``), point
    ``loop`` at the running loop, ``restore()`` at the end."""

    def __init__(self) -> None:
        self.loop = None  # anything with stop(); None: a signal raises
        self.received: int | None = None
        # A loop whose tick hangs (a stuck driver or model) never gets to its stop: if the loop has
        # not finished this long after a signal, on_stuck(signum) runs and the process exits.
        self.stuck_exit_s: float | None = None
        self.on_stuck = None
        self._deferring = False
        self._previous: dict[int, object] = {}
        self._unheard: int | None = None  # a start-up Interrupted raised, not yet heard
        self._unheard_lock = threading.Lock()
        self._wakeup: tuple[int, int] | None = None  # the pipe the C-level handler writes each signal to
        self._wakeup_thread: threading.Thread | None = None
        self._previous_wakeup_fd = -1
        self._stuck_armed = False
        self._ignoring = False

    def install(self) -> "Signals":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = catch(sig, self._on_signal)
            # Python runs _on_signal only when the main thread gets back to the interpreter; a tick stuck
            # in native code (a driver, ATen) never does. The C-level handler still writes the signal to
            # this pipe, and a thread reading it arms the stuck-tick exit whatever the main thread does.
            read_fd, write_fd = os.pipe()
            os.set_blocking(write_fd, False)
            self._wakeup = (read_fd, write_fd)
            self._previous_wakeup_fd = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
            self._wakeup_thread = threading.Thread(target=self._watch_wakeups, args=(read_fd,), name="walkaid-signal-wakeup",
                                                   daemon=True)
            self._wakeup_thread.start()
        return self

    def _watch_wakeups(self, read_fd: int) -> None:
        try:
            while data := os.read(read_fd, 64):  # b"": restore() closed the write end
                for signum in data:
                    if signum in (signal.SIGINT, signal.SIGTERM):
                        self._arm_stuck_exit(signum)
        finally:
            os.close(read_fd)

    def _arm_stuck_exit(self, signum: int) -> None:
        loop = self.loop
        if loop is None or self.stuck_exit_s is None or self._stuck_armed or getattr(loop, "finished", None) is None:
            return
        self._stuck_armed = True
        threading.Thread(target=self._exit_if_stuck, args=(loop, signum), name="walkaid-stuck-exit", daemon=True).start()

    def _exit_if_stuck(self, loop, signum: int) -> None:
        """After ``stuck_exit_s`` without the loop finishing: ``on_stuck`` (at most CLOSE_DOWN_S; it returns
        False when the main thread turned out to be closing down itself), then the exit. Nothing here
        waits on the main thread, the logging lock included, before the deadline is set."""
        if loop.finished.wait(self.stuck_exit_s):
            return
        outcome: list[bool] = []

        def close_down() -> None:
            log.error("stopping (%s): the loop did not finish its tick within %.0f s (it hangs); exiting without it",
                      signal.Signals(signum).name, self.stuck_exit_s)
            try:
                outcome.append(self.on_stuck(signum) if self.on_stuck is not None else True)
            except Exception:
                log.exception("closing down after %s", signal.Signals(signum).name)
                outcome.append(True)

        closer = threading.Thread(target=close_down, name="walkaid-stuck-close", daemon=True)
        closer.start()
        closer.join(CLOSE_DOWN_S)
        if outcome == [False]:
            return  # the tick came back and the main thread closes down
        os._exit(128 + signum)  # the main thread is stuck in the tick: nothing else can end the process

    def ignore_further(self) -> None:
        """From now on a signal changes nothing (the run is closing down on its own and ends soon)."""
        self._ignoring = True

    def _on_signal(self, signum, _frame) -> None:
        if self._ignoring:
            return
        if self._unheard is not None:  # start-up has not heard its Interrupted (or is being resent it)
            if self._deferring:
                return  # the block raises it when it ends
            raise Interrupted(self._unheard)
        first = self.received is None
        if not first:
            if signum == signal.SIGTERM:
                return
            raise Interrupted(signum)
        self.received = signum
        if self._deferring:
            return
        if self.loop is None:
            self._raise_at_start_up(signum)
        threading.Thread(target=self._stop_loop, args=(self.loop, signum), name="walkaid-signal", daemon=True).start()

    def _raise_at_start_up(self, signum: int) -> None:
        self._unheard = signum
        threading.Thread(target=self._resend, name="walkaid-signal-resend", daemon=True).start()
        raise Interrupted(signum)

    def _resend(self) -> None:
        while True:
            time.sleep(RESEND_S)
            with self._unheard_lock:
                if self._unheard is None:
                    return
                log.debug("start-up has not heard %s yet; raising it again", signal.Signals(self._unheard).name)
                signal.pthread_kill(threading.main_thread().ident, self._unheard)  # a real signal: it wakes a blocked wait

    def heard(self) -> None:
        """Start-up caught its Interrupted: stop raising it again."""
        with self._unheard_lock:
            self._unheard = None

    @staticmethod
    def _stop_loop(loop, signum: int) -> None:
        log.info("stopping (%s)", signal.Signals(signum).name)
        loop.stop()

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """A block a first signal must not interrupt: it is recorded, and raises when the block ends."""
        self._deferring = True
        try:
            yield
        finally:
            self._deferring = False
        if self.received is not None and self.loop is None:
            raise Interrupted(self.received)  # raised here, not in a handler: it cannot be dropped

    @property
    def exit_code(self) -> int:
        return 0 if self.received is None else 128 + self.received

    def restore(self) -> None:
        """The handlers as they were (from the main thread only, as installed; elsewhere: the process is ending)."""
        self.heard()
        if threading.current_thread() is not threading.main_thread():
            return
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()
        if self._wakeup is not None:
            signal.set_wakeup_fd(self._previous_wakeup_fd)
            os.close(self._wakeup[1])  # the reading thread sees the end, and closes its side
            self._wakeup = None
            self._wakeup_thread.join(1.0)  # gone before the interpreter ends (a thread still ending then can abort it)

    def __enter__(self) -> "Signals":
        return self.install()

    def __exit__(self, *_exc) -> None:
        self.restore()


def worker_signals() -> None:
    """A worker process's initializer: the parent alone answers Ctrl-C, and SIGTERM ends the
    worker at once (forked workers would inherit the parent's raising handler and print tracebacks)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextmanager
def worker_pool(jobs: int, flag: str = "--jobs") -> Iterator:
    """A ProcessPoolExecutor of ``jobs`` workers that ends with the parent: on Ctrl-C or SIGTERM
    the queued work is cancelled and the running workers are ended, not waited for; a worker
    that died (killed, out of memory) is one UserError line naming ``flag``."""
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from walkaid.errors import UserError

    others = set(multiprocessing.active_children())  # children that are not this pool's workers
    pool = ProcessPoolExecutor(jobs, initializer=worker_signals)
    try:
        yield pool
    except BrokenProcessPool:
        _end(pool, others)
        raise UserError(f"a worker process died (killed, or out of memory?): run again, with a smaller {flag} "
                        "if memory is short") from None
    except BaseException:
        _end(pool, others)
        raise
    pool.shutdown(wait=True)


def map_in_workers(fn, work: list, jobs: int, *, desc: str, unit: str) -> list:
    """``[fn(job) for job in work]``, in this process (``jobs`` 1) or in a :func:`worker_pool`, in order,
    with a progress bar of ``unit``s."""
    from tqdm import tqdm

    results = []
    with tqdm(total=len(work), unit=unit, desc=desc, disable=None) as bar:
        if jobs == 1:
            for job in work:
                results.append(fn(job))
                bar.update(1)
            return results
        with worker_pool(jobs) as pool:
            for result in pool.map(fn, work):
                results.append(result)
                bar.update(1)
    return results


def _end(pool, others: set) -> None:
    workers = [child for child in multiprocessing.active_children() if child not in others]
    pool.shutdown(wait=False, cancel_futures=True)
    for process in workers:
        if process.is_alive():
            process.terminate()


def describe(signum: int | None) -> str:
    """What a person did: "Ctrl-C" for SIGINT (or a plain KeyboardInterrupt), else the signal's name."""
    return "Ctrl-C" if signum in (None, signal.SIGINT) else signal.Signals(signum).name
