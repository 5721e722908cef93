"""SIGINT and SIGTERM while the loop runs: stop after the current tick, never mid-operation.

A signal handler that raises lands wherever the main thread happens to be, including inside a
``with lock:`` of a queue that a writer thread waits on; the cleanup then waits on that lock
for ever (CPython cannot make ``with`` atomic against asynchronous exceptions). So while the
loop runs, the first signal only asks it to stop, and the command finishes its outputs from
a known point. Before the loop runs (start-up) or after a first signal, a signal raises
:class:`~walkaid.errors.Interrupted`: start-up is abandoned at once, and a second Ctrl-C stops
waiting for a clean exit. Inside :meth:`Signals.deferred` (loading the model: importing torch
and its C++ initialisation, where an exception can abort the process) a first signal is only
recorded, and raises when the block ends. ``walkaid run`` and ``walkaid replay`` both use it.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from walkaid.errors import Interrupted

log = logging.getLogger(__name__)


class Signals:
    """Install in the main thread (``install()``, or ``with Signals() as signals:``), point
    ``loop`` at the running loop, ``restore()`` at the end."""

    def __init__(self) -> None:
        self.loop = None  # anything with stop(); None: a signal raises
        self.received: int | None = None
        self._deferring = False
        self._previous: dict[int, object] = {}

    def install(self) -> "Signals":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, signum, _frame) -> None:
        first = self.received is None
        self.received = signum
        if first and self._deferring:
            log.info("%s: stopping once the model has loaded", signal.Signals(signum).name)
            return
        if self.loop is None or not first:
            raise Interrupted(signum)
        log.info("stopping (%s)", signal.Signals(signum).name)
        self.loop.stop()

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """A block a first signal must not interrupt: it is recorded, and raises when the block ends."""
        self._deferring = True
        try:
            yield
        finally:
            self._deferring = False
        if self.received is not None and self.loop is None:
            raise Interrupted(self.received)

    @property
    def exit_code(self) -> int:
        return 0 if self.received is None else 128 + self.received

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def __enter__(self) -> "Signals":
        return self.install()

    def __exit__(self, *_exc) -> None:
        self.restore()


def describe(signum: int | None) -> str:
    """What a person did: "Ctrl-C" for SIGINT (or a plain KeyboardInterrupt), else the signal's name."""
    return "Ctrl-C" if signum in (None, signal.SIGINT) else signal.Signals(signum).name
