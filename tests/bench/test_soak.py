"""The soak's tally of "recovered": the fault episodes that ended while the way was SAFE, and what followed each.

The soak's random frames keep the way UNSAFE, where "recovered" is rightly held back: two 5-minute soaks
played none in 8 fault episodes, which could not tell a broken "recovered" from a suppressed one.
"""

import json

from walkaid.bench.soak import RecoveryTally, format_soak
from walkaid.runtime.clock import VirtualClock
from walkaid.runtime.loop import TickRecord

from tests.runtime.fakes import ScriptedModel, ScriptedSource, make_loop


def _tally(ticks):
    """``ticks``: (state, fault, sound) per tick."""
    tally = RecoveryTally()
    for i, (state, fault, sound) in enumerate(ticks):
        tally.observe(TickRecord(index=i, t_s=i / 3, scheduled_s=i / 3, state=state, fault=fault, sound=sound))
    return tally


FAULT = "camera lost: no frame for 1.0 s"


def test_each_fault_that_ends_while_safe_owes_a_recovered_and_a_missing_one_shows():
    answered = _tally([("SAFE", None, "ready"), ("SAFE", FAULT, "fault"), ("SAFE", FAULT, None),
                       ("SAFE", None, None), ("SAFE", None, "recovered")])
    assert (answered.ended_safe, answered.recovered, answered.cut_off, answered.unanswered) == (1, 1, 0, 0)
    broken = _tally([("SAFE", None, "ready"), ("SAFE", FAULT, "fault"), ("SAFE", None, None), ("SAFE", None, None)])
    assert (broken.ended_safe, broken.recovered, broken.unanswered) == (1, 0, 1)


def test_a_hazard_or_a_new_fault_first_cuts_the_recovered_off_and_an_unsafe_end_owes_none():
    hazard_first = _tally([("SAFE", FAULT, "fault"), ("SAFE", None, None), ("UNSAFE", None, "hazard"), ("SAFE", None, None)])
    assert (hazard_first.ended_safe, hazard_first.cut_off, hazard_first.unanswered) == (1, 1, 0)
    fault_again = _tally([("SAFE", FAULT, "fault"), ("SAFE", None, None), ("SAFE", FAULT, None), ("SAFE", None, "recovered")])
    # the second episode ended SAFE and got its "recovered"; the first was cut off by the second
    assert (fault_again.ended_safe, fault_again.recovered, fault_again.cut_off, fault_again.unanswered) == (2, 1, 1, 0)
    unsafe_end = _tally([("UNSAFE", FAULT, "fault"), ("UNSAFE", None, None), ("UNSAFE", None, "hazard")])
    assert (unsafe_end.ended_safe, unsafe_end.unanswered) == (0, 0)  # the soak's usual case: nothing owed


def test_the_tally_agrees_with_the_real_loop_on_a_camera_loss():
    """The loop and its scheduler, as the soak runs them, on a virtual clock: a loss while SAFE gives one "recovered"."""
    for p, owed in ((0.9, 1), (0.1, 0)):
        clock = VirtualClock(100.0)
        tally = RecoveryTally()
        source = ScriptedSource(clock, dark=lambda t: 102.0 <= t < 105.0)
        loop, records, _ = make_loop(ScriptedModel([p]), clock=clock, source=source, observers=[tally.observe],
                                     lost_after_s=1.0, recover_after_s=2.0)
        loop.start(3.0, 3 * 12)
        assert loop.summary.faults == 1, p
        assert (tally.ended_safe, tally.recovered, tally.unanswered) == (owed, owed, 0), p
        assert [r.sound for r in records].count("recovered") == owed, p


def test_the_report_prints_the_tally_beside_the_recovered_played():
    r = {"ticks": 900, "seconds": 300.0, "rate_hz": 3.0, "expected_ticks": 900, "skipped_ticks": 0, "model": "m.pt",
         "on_time_fraction": 1.0, "lateness_ms": {"p50": 1.0, "p99": 2.0, "max": 3.0}, "rss_start_mib": 100.0,
         "rss_end_mib": 101.0, "cpu_percent_of_one_core": 50.0, "flickers": 42, "dropouts": 6, "camera_reconnects": 6,
         "fault_episodes": 8, "fault_sounds": 12, "recovered_sounds": 0, "hazard_sounds": 300, "stalls_injected": 2,
         "stalls_logged": 2, "stall_events": 2, "audio_reopened": 2, "first_sound_fault_s": [0.6, 0.6],
         "fault_episodes_ended_safe": 1, "ended_safe_then_recovered": 0, "ended_safe_then_cut_off": 0, "ended_safe_unanswered": 1}
    line = next(line for line in format_soak(r).splitlines() if line.strip().startswith("recovered:"))
    assert "1 fault episodes ended while the way was SAFE: 0 followed by \"recovered\"" in line
    assert "1 neither" in line and "0 \"recovered\" played" in line


def test_each_stall_is_credited_only_with_a_fault_that_began_while_it_lasted():
    """Found by an audit: the first sound fault after a stall's start was credited to it, even the earlier
    stall's fault still sounding (a 0.2 s detection), and a stall that raised none gave NaN in the JSON."""
    from walkaid.bench.soak import sound_fault_delays

    def tick(t_s, fault=None):
        return {"tick": int(t_s * 10), "t_s": 100.0 + t_s, "fault": fault}

    lost = "sound output lost: a call stalled"
    events = [tick(1.0), tick(2.6, lost), tick(3.0, lost), {"event": "audio_stall", "t_s": 102.5}, tick(4.2, lost), tick(5.0),
              tick(8.0), tick(9.5, "camera lost: no frame")]
    # stall 1 at 2 s: its fault began at 2.6 s; stall 2 at 4 s: the fault then was stall 1's; stall 3 at 8 s: none
    assert sound_fault_delays(events, 100.0, [2.0, 4.0, 8.0], 1.5) == ([0.6, None, None], [False, True, False])


def test_the_report_of_a_run_too_short_to_measure_says_so_and_its_json_has_no_nan(capsys):
    from walkaid.bench.report import emit, envelope

    r = {"ticks": 0, "seconds": 0.1, "rate_hz": 3.0, "expected_ticks": 0, "skipped_ticks": 0, "model": "m.pt",
         "on_time_fraction": 0.0, "lateness_ms": {}, "rss_start_mib": None, "rss_end_mib": 101.0, "cpu_percent_of_one_core": 5.0,
         "flickers": 0, "dropouts": 0, "camera_reconnects": 0, "fault_episodes": 0, "fault_sounds": 0, "recovered_sounds": 0,
         "hazard_sounds": 0, "stalls_injected": 2, "stalls_logged": 0, "stall_events": 0, "audio_reopened": 0,
         "first_sound_fault_s": [None, None], "stall_began_in_sound_fault": [False, True], "fault_episodes_ended_safe": 0, "ended_safe_then_recovered": 0,
         "ended_safe_then_cut_off": 0, "ended_safe_unanswered": 0}
    table = format_soak(r)
    assert "no tick ran" in table and "RSS not measured after a warm-up" in table
    assert "a sound-output fault began after each stall began: none, none (one was already sounding)" in table
    emit(envelope("soak", {}, {**r, "cpu_percent_of_one_core": float("nan")}), table, "-")
    text = capsys.readouterr().out
    assert "NaN" not in text and json.loads(text)["results"]["cpu_percent_of_one_core"] is None
