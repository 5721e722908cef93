"""Signals: while the loop runs a first signal only asks it to stop; otherwise a signal raises."""

import multiprocessing
import os
import signal
import threading
import time

import pytest

from walkaid.errors import Interrupted
from walkaid.errors import UserError
from walkaid.runtime.signals import Signals, describe, worker_pool


class FakeLoop:
    def __init__(self):
        self.stopped = threading.Event()
        self.stopped_by = None

    def stop(self):
        self.stopped_by = threading.current_thread()
        self.stopped.set()


def test_a_first_signal_stops_the_running_loop_from_another_thread_and_a_second_ctrl_c_raises():
    loop = FakeLoop()
    with Signals() as signals:
        signals.loop = loop
        signal.raise_signal(signal.SIGINT)  # no exception: the loop finishes its tick and stops
        assert loop.stopped.wait(5)
        # Not from the handler itself: the main thread may hold the lock Event.set needs.
        assert loop.stopped_by is not threading.main_thread()
        assert signals.received == signal.SIGINT and signals.exit_code == 130
        with pytest.raises(Interrupted) as second:
            signal.raise_signal(signal.SIGINT)
    assert second.value.exit_code == 130


def test_a_repeated_sigterm_is_ignored_while_the_outputs_are_finished():
    loop = FakeLoop()
    with Signals() as signals:
        signals.loop = loop
        signal.raise_signal(signal.SIGTERM)
        assert loop.stopped.wait(5)
        signal.raise_signal(signal.SIGTERM)  # a supervisor repeating itself: no exception
        time.sleep(0.01)
    assert signals.exit_code == 143


def test_before_the_loop_runs_a_signal_raises_and_the_handlers_are_restored():
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    with pytest.raises(Interrupted) as stopped:
        with Signals():
            signal.raise_signal(signal.SIGTERM)
    assert stopped.value.exit_code == 143
    assert {sig: signal.getsignal(sig) for sig in before} == before


class BusyFinaliser:
    """An object whose __del__ runs until a signal's handler raises inside it (at most 5 s)."""

    def __del__(self):
        until = time.monotonic() + 5
        while time.monotonic() < until:
            pass


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_start_up_signal_dropped_inside_a_finaliser_is_raised_again(signum, monkeypatch):
    """CPython prints and drops an exception a handler raises inside __del__; start-up must still end."""
    import walkaid.runtime.signals as signals_module

    monkeypatch.setattr(signals_module, "RESEND_S", 0.2)
    unraisable = []
    monkeypatch.setattr("sys.unraisablehook", unraisable.append)
    with Signals() as signals:
        threading.Timer(0.1, signal.pthread_kill, (threading.main_thread().ident, signum)).start()
        finaliser = BusyFinaliser()
        with pytest.raises(Interrupted) as stopped:
            del finaliser  # the signal lands in __del__ and is dropped there...
            assert [type(u.exc_value) for u in unraisable] == [Interrupted]
            waiting = time.monotonic()
            threading.Event().wait(5)  # ...as start-up would go on waiting for a camera: the raise comes again
        signals.heard()
    assert stopped.value.exit_code == 128 + signum
    assert time.monotonic() - waiting < 2.5  # it woke the blocked wait, not after it


def test_once_start_up_heard_its_signal_it_is_not_raised_again(monkeypatch):
    import walkaid.runtime.signals as signals_module

    monkeypatch.setattr(signals_module, "RESEND_S", 0.05)
    with Signals() as signals:
        with pytest.raises(Interrupted):
            signal.raise_signal(signal.SIGTERM)
        signals.heard()
        time.sleep(0.3)  # several resend periods: nothing is raised into the cleanup


def test_a_resent_signal_waits_for_the_end_of_a_model_load(monkeypatch):
    import walkaid.runtime.signals as signals_module

    monkeypatch.setattr(signals_module, "RESEND_S", 0.05)
    monkeypatch.setattr("sys.unraisablehook", lambda _: None)
    with Signals() as signals:
        threading.Timer(0.1, signal.pthread_kill, (threading.main_thread().ident, signal.SIGTERM)).start()
        finaliser = BusyFinaliser()
        del finaliser  # dropped: start-up goes on into the model load
        with pytest.raises(Interrupted):
            with signals.deferred():
                time.sleep(0.5)  # resends land here: held, not raised into the import
                loaded = True
        signals.heard()
    assert loaded


def test_what_a_person_did_is_named():
    assert describe(signal.SIGINT) == describe(None) == "Ctrl-C" and describe(signal.SIGTERM) == "SIGTERM"


def test_a_signal_while_the_model_loads_is_held_until_the_load_is_done():
    loaded = []
    with pytest.raises(Interrupted) as stopped:
        with Signals() as signals:
            with signals.deferred():
                signal.raise_signal(signal.SIGTERM)  # recorded, not raised half-way through the load
                loaded.append("model")
    assert loaded == ["model"] and stopped.value.exit_code == 143


def test_a_second_ctrl_c_while_the_model_loads_raises_at_once():
    with pytest.raises(Interrupted):
        with Signals() as signals:
            with signals.deferred():
                signal.raise_signal(signal.SIGINT)
                signal.raise_signal(signal.SIGINT)
                pytest.fail("the second Ctrl-C did not raise")


def _worker_handlers(_):
    return signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)


def _dies(_):
    os.kill(os.getpid(), signal.SIGKILL)


def _sleeps(seconds):
    time.sleep(seconds)
    return os.getpid()


def test_pool_workers_leave_signals_to_the_parent_and_end_with_it():
    """Found by a reviewer: forked workers of `evaluate --jobs 2` inherited walkaid's raising SIGTERM handler
    (tracebacks, and a broken pool ran on); a stopped parent waited for every running walk."""
    def raising(signum, _frame):
        raise Interrupted(signum)

    previous = signal.signal(signal.SIGTERM, raising)
    try:
        with worker_pool(2) as pool:
            assert list(pool.map(_worker_handlers, [0, 1])) == [(signal.SIG_IGN, signal.SIG_DFL)] * 2
        with pytest.raises(UserError, match="a worker process died .*smaller --jobs"):
            with worker_pool(2) as pool:
                list(pool.map(_dies, [0]))
        bystander = multiprocessing.Process(target=_sleeps, args=(30,))  # a child that is not the pool's
        bystander.start()
        started = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            with worker_pool(2) as pool:
                futures = [pool.submit(_sleeps, 30) for _ in range(6)]
                time.sleep(1.0)  # both workers busy, one walk in the call queue, three waiting
                raise KeyboardInterrupt
        assert time.monotonic() - started < 10 and not any(f.done() and not f.cancelled() for f in futures)  # not waited for
        deadline = time.monotonic() + 5
        while multiprocessing.active_children() != [bystander] and time.monotonic() < deadline:
            time.sleep(0.1)
        assert multiprocessing.active_children() == [bystander]  # the running workers ended, nothing else
        bystander.terminate()
        bystander.join()
    finally:
        signal.signal(signal.SIGTERM, previous)


def _square(x):
    return x * x


def test_map_in_workers_keeps_the_order_in_this_process_and_in_workers():
    from walkaid.runtime.signals import map_in_workers

    for jobs in (1, 2):
        assert map_in_workers(_square, [3, 1, 2], jobs, desc="test", unit="job") == [9, 1, 4]


def test_a_signal_the_process_was_started_ignoring_stays_ignored():
    """A shell starts a background job (`walkaid run &`) with SIGINT ignored, so that a Ctrl-C meant
    for the foreground command does not stop the aid; every handler walkaid installs keeps it so."""
    from walkaid.cli import _sigterm_raises
    from walkaid.train.loop import graceful_stop

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        loop = FakeLoop()
        with Signals() as signals:
            signals.loop = loop
            signal.raise_signal(signal.SIGINT)
            time.sleep(0.05)
            assert signals.received is None and not loop.stopped.is_set()
            signal.raise_signal(signal.SIGTERM)  # not ignored: it still stops the loop
            assert loop.stopped.wait(5)
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        with graceful_stop() as stop:
            signal.raise_signal(signal.SIGINT)
            assert not stop.requested
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
    previous = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        assert _sigterm_raises() == signal.SIG_IGN
        signal.raise_signal(signal.SIGTERM)  # no Interrupted
    finally:
        signal.signal(signal.SIGTERM, previous)
