"""Signals: while the loop runs a first signal only asks it to stop; otherwise a signal raises."""

import signal
import threading
import time

import pytest

from walkaid.errors import Interrupted
from walkaid.runtime.signals import Signals, describe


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
