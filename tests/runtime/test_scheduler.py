import pytest

from walkaid.runtime.scheduler import PRIORITY, SchedulerSettings, Sound, WarningScheduler

DURATIONS = {Sound.READY: 0.4, Sound.RECOVERED: 0.4, Sound.HAZARD: 0.4, Sound.URGENT: 0.6, Sound.FAULT: 0.7, Sound.ALIVE: 0.05}
TICK_S = 1 / 3


def drive(scheduler, script, start_s=0.0, ticks=None):
    """script(t) -> dict(hazard=, fault=, inference_ok=); returns [(t, Cue)] for every cue."""
    cues = []
    n = ticks if ticks is not None else 60
    for k in range(n):
        t = start_s + k * TICK_S
        cue = scheduler.update(t, **{"hazard": False, "fault": False, "inference_ok": True, **script(t)})
        if cue:
            cues.append((round(t, 6), cue))
    return cues


def make(**settings):
    return WarningScheduler(SchedulerSettings(**settings), DURATIONS)


def test_ready_plays_once_after_the_first_inference_only():
    s = make()
    assert s.update(0.0, hazard=False, fault=False, inference_ok=False) is None
    cue = s.update(0.33, hazard=False, fault=False, inference_ok=True)
    assert cue.sound is Sound.READY
    assert all(c.sound is not Sound.READY for _, c in drive(s, lambda t: {}, start_s=1.0))


def test_hazard_starts_at_once_and_repeats_at_the_interval():
    s = make(hazard_repeat_s=2.0, escalate_after_s=30, urgent_after_s=60)
    s.update(0.0, hazard=False, fault=False, inference_ok=True)  # ready
    cues = drive(s, lambda t: {"hazard": t >= 1.0}, start_s=0.0, ticks=30)
    hazard_times = [t for t, c in cues if c.sound is Sound.HAZARD]
    assert hazard_times[0] == pytest.approx(1.0)
    assert hazard_times[1:4] == pytest.approx([3.0, 5.0, 7.0])


def test_escalates_faster_then_urgent():
    s = make(hazard_repeat_s=2.0, escalate_after_s=4.0, urgent_after_s=8.0, cooldown_s=0)
    s.update(-1.0, hazard=False, fault=False, inference_ok=True)
    cues = drive(s, lambda t: {"hazard": True}, ticks=40)
    times = {c.sound: [] for _, c in cues}
    for t, c in cues:
        times[c.sound].append(t)
    hazard = times[Sound.HAZARD]
    assert hazard[:3] == pytest.approx([0.0, 2.0, 4.0])
    assert hazard[3:] == pytest.approx([5.0, 6.0, 7.0])  # twice as fast after 4 s
    assert times[Sound.URGENT][0] == pytest.approx(8.0)
    assert all(b - a == pytest.approx(1.0) for a, b in zip(times[Sound.URGENT], times[Sound.URGENT][1:]))


def test_a_long_hazard_settles_back_to_the_slower_rhythm_but_never_stops():
    """Found by a helper: two minutes in front of a wall gave 112 urgent sounds, one a second."""
    s = make(hazard_repeat_s=2.0, escalate_after_s=4.0, urgent_after_s=8.0, settle_after_s=30.0)
    s.update(-1.0, hazard=False, fault=False, inference_ok=True)
    cues = drive(s, lambda t: {"hazard": True}, ticks=3 * 120)
    urgent = [t for t, c in cues if c.sound is Sound.URGENT]
    gaps = [(a, b - a) for a, b in zip(urgent, urgent[1:])]
    assert all(g == pytest.approx(1.0) for a, g in gaps if a < 29.0)
    assert all(g == pytest.approx(2.0) for a, g in gaps if a >= 30.0)  # still urgent, every 2 s, to the end
    assert urgent[-1] >= 118.0 and len(urgent) < 112
    never = make(hazard_repeat_s=2.0, escalate_after_s=4.0, urgent_after_s=8.0, settle_after_s=0.0)
    never.update(-1.0, hazard=False, fault=False, inference_ok=True)
    assert len([c for _, c in drive(never, lambda t: {"hazard": True}, ticks=3 * 120) if c.sound is Sound.URGENT]) == 112


def test_cooldown_keeps_a_flickering_hazard_on_the_repeat_rhythm():
    flicker = lambda t: {"hazard": int(t * 3 + 1e-6) % 3 != 2}  # unsafe 2 ticks, clear 1 tick
    with_cooldown = make(hazard_repeat_s=2.0, escalate_after_s=30, urgent_after_s=60, cooldown_s=3.0)
    without = make(hazard_repeat_s=2.0, escalate_after_s=30, urgent_after_s=60, cooldown_s=0.0)
    for s in (with_cooldown, without):
        s.update(-1.0, hazard=False, fault=False, inference_ok=True)
    calm = [t for t, c in drive(with_cooldown, flicker, ticks=30) if c.sound is Sound.HAZARD]
    chatty = [t for t, c in drive(without, flicker, ticks=30) if c.sound is Sound.HAZARD]
    assert len(chatty) == 10  # every return warns at once
    assert len(calm) >= 4 and calm[-1] >= 8.0  # on the 2 s rhythm throughout, not silenced (found by an audit)
    assert all(b - a >= 2.0 - 1e-6 for a, b in zip(calm, calm[1:]))
    assert all(b - a <= 2.0 + TICK_S + 1e-6 for a, b in zip(calm, calm[1:]))  # never held back beyond one repeat
    assert len(calm) < len(chatty)


def test_a_new_hazard_after_the_cooldown_warns_immediately():
    s = make(hazard_repeat_s=2.0, cooldown_s=1.0)
    s.update(-1.0, hazard=False, fault=False, inference_ok=True)
    s.update(0.0, hazard=True, fault=False, inference_ok=True)
    for t in (0.4, 0.8, 1.2, 1.6):
        s.update(t, hazard=False, fault=False, inference_ok=True)
    cue = s.update(2.0 - 0.3, hazard=True, fault=False, inference_ok=True)
    assert cue is not None and cue.sound is Sound.HAZARD


def test_fault_interrupts_hazard_and_silences_it_then_recovered():
    s = make(fault_repeat_s=5.0)
    s.update(0.0, hazard=False, fault=False, inference_ok=True)
    s.update(1.0, hazard=True, fault=False, inference_ok=True)
    cue = s.update(1.2, hazard=True, fault=True, inference_ok=False)  # hazard still playing
    assert cue.sound is Sound.FAULT and cue.interrupts is Sound.HAZARD
    during = [s.update(1.2 + k * TICK_S, hazard=True, fault=True, inference_ok=False) for k in range(1, 20)]
    played = [c for c in during if c]
    assert [c.sound for c in played] == [Sound.FAULT]  # one repeat after 5 s, no hazard meanwhile
    assert played[0].start_s == pytest.approx(1.2 + 15 * TICK_S)
    after = [s.update(9.0 + k * TICK_S, hazard=False, fault=False, inference_ok=True) for k in range(4)]
    assert [c.sound for c in after if c] == [Sound.RECOVERED]


def test_lower_priority_waits_for_the_current_sound_and_never_overlaps():
    s = make()
    assert s.update(0.0, hazard=False, fault=False, inference_ok=True).sound is Sound.READY
    assert s.update(1.0, hazard=False, fault=True, inference_ok=False).sound is Sound.FAULT  # 0.7 s long
    assert s.update(1.2, hazard=False, fault=False, inference_ok=True) is None  # recovered waits
    cue = s.update(1.75, hazard=False, fault=False, inference_ok=True)  # the fault sound ended at 1.7
    assert cue.sound is Sound.RECOVERED and cue.interrupts is None


def test_good_news_never_follows_a_warning():
    """A rising "ready" or "recovered" just after a hazard sound would be heard as an all-clear."""
    s = make()
    assert s.update(0.0, hazard=True, fault=False, inference_ok=True).sound is Sound.HAZARD  # says: it works
    cues = drive(s, lambda t: {"hazard": t < 3.0}, start_s=TICK_S, ticks=30)
    assert [c.sound for _, c in cues] == [Sound.HAZARD]  # the repeat at 2 s; "ready" was dropped, not delayed
    s = make()
    s.update(0.0, hazard=False, fault=False, inference_ok=True)
    assert s.update(1.0, hazard=False, fault=True, inference_ok=False).sound is Sound.FAULT
    cues = drive(s, lambda t: {"hazard": True}, start_s=1.0 + TICK_S, ticks=3)  # unsafe as the fault clears
    assert [c.sound for _, c in cues] == [Sound.HAZARD]  # at 1.67, when the fault sound has ended; no "recovered"


def test_a_lost_sound_output_keeps_the_hazard_warnings_going():
    """Its fault sound repeats, but the hazard information is good: the episode and its rhythm go on."""
    s = make()
    assert s.update(0.0, hazard=True, fault=False, inference_ok=True).sound is Sound.HAZARD
    cues = drive(s, lambda t: {"hazard": True, "fault": 2.9 < t < 3.2, "decision_fresh": True},
                 start_s=TICK_S, ticks=30)
    assert [(t, c.sound) for t, c in cues][:3] == [(2.0, Sound.HAZARD), (3.0, Sound.FAULT), (4.0, Sound.HAZARD)]
    assert cues[3] == (5.0, cues[3][1]) and cues[3][1].sound is Sound.HAZARD  # escalated at 4 s: every second
    other = make()
    other.update(0.0, hazard=True, fault=False, inference_ok=True)
    cues = drive(other, lambda t: {"hazard": True, "fault": 2.9 < t < 3.2}, start_s=TICK_S, ticks=30)
    assert [(t, c.sound) for t, c in cues][:4] == [(2.0, Sound.HAZARD), (3.0, Sound.FAULT), (4.0, Sound.HAZARD),
                                                   (5.0, Sound.HAZARD)]
    # a stale tick (camera or model fault) counts as clear: within the cooldown the episode goes on


def test_only_unsafe_time_escalates():
    """Found by a helper: the escalation clock ran from the episode's first onset, clear spells included,
    so a return 3 s after a 4 s alarm was "stop" at once, and one UNSAFE tick every 3 s was urgent forever."""
    s = make(hazard_repeat_s=2.0, escalate_after_s=4.0, urgent_after_s=8.0, cooldown_s=3.0)
    s.update(-1.0, hazard=False, fault=False, inference_ok=True)
    cues = drive(s, lambda t: {"hazard": t < 4.0 or t > 6.9}, ticks=45)  # 4 s unsafe, 2.9 s clear, unsafe again
    back = [(t, c.sound) for t, c in cues if t > 6.9]
    assert back[0][1] is Sound.HAZARD  # the return is a hazard sound, not "stop"
    urgent = [t for t, c in cues if c.sound is Sound.URGENT]
    assert urgent and urgent[0] >= 4.0 + 6.9 - 1e-6  # after 8 s of UNSAFE time: 4 s before the spell, 4 s after
    flicker = make(hazard_repeat_s=2.0, escalate_after_s=4.0, urgent_after_s=8.0, cooldown_s=3.0)
    one_tick_in_nine = drive(flicker, lambda t: {"hazard": round(t * 3) % 9 == 0}, ticks=180)  # 60 s
    assert not [c for _, c in one_tick_in_nine if c.sound is Sound.URGENT]


def test_fresh_decisions_warn_while_a_fault_lasts():
    """Found by a helper: one model error every 8 frames kept the aid in a fault, and the hazard in front of
    the wearer, which the other 7 frames showed, was never warned of between the fault sounds."""
    s = make(hazard_repeat_s=2.0, escalate_after_s=4.0, urgent_after_s=8.0, fault_repeat_s=5.0)
    s.update(-1.0, hazard=False, fault=False, inference_ok=True)
    error = lambda t: round(t * 3) % 8 == 4  # noqa: E731
    cues = drive(s, lambda t: {"hazard": True, "fault": t >= 1.0, "decision_fresh": not error(t),
                               "inference_ok": not error(t)}, ticks=60)
    sounds = [c.sound for _, c in cues]
    assert Sound.FAULT in sounds and Sound.URGENT in sounds
    warnings = [t for t, c in cues if c.sound in (Sound.HAZARD, Sound.URGENT)]
    assert max(b - a for a, b in zip(warnings, warnings[1:])) <= 2.0 + 2 * TICK_S + 1e-6
    assert not any(error(t) for t in warnings)  # never on a stale tick


def test_higher_priority_always_interrupts_lower():
    for lower, higher in [(Sound.READY, Sound.HAZARD), (Sound.HAZARD, Sound.FAULT), (Sound.ALIVE, Sound.HAZARD)]:
        assert PRIORITY[higher] > PRIORITY[lower]
    s = make()
    assert s.update(0.0, hazard=False, fault=False, inference_ok=True).sound is Sound.READY
    cue = s.update(0.1, hazard=True, fault=False, inference_ok=True)
    assert cue.sound is Sound.HAZARD and cue.interrupts is Sound.READY


def test_recovered_not_ready_when_the_fault_came_before_any_inference():
    s = make()
    assert s.update(0.0, hazard=False, fault=True, inference_ok=False).sound is Sound.FAULT
    cue = s.update(2.0, hazard=False, fault=False, inference_ok=True)
    assert cue.sound is Sound.READY


def test_alive_tick_only_when_enabled_and_quiet():
    off = drive(make(alive_tick_s=0.0), lambda t: {}, ticks=60)
    assert [c.sound for _, c in off] == [Sound.READY]
    on = drive(make(alive_tick_s=5.0), lambda t: {}, ticks=60)  # 20 s
    alive = [t for t, c in on if c.sound is Sound.ALIVE]
    assert alive == pytest.approx([5.0, 10.0, 15.0])
    busy = drive(make(alive_tick_s=5.0), lambda t: {"hazard": True}, ticks=60)
    assert not [c for _, c in busy if c.sound is Sound.ALIVE]
    # a hazard whose repeats are further apart than the alive tick: still no "all is well" tick in front of it
    # (found by an audit: with the 2 s repeat above, the alive tick was never due anyway)
    slow = drive(make(alive_tick_s=2.0, hazard_repeat_s=10.0, escalate_after_s=30, urgent_after_s=60),
                 lambda t: {"hazard": True}, ticks=60)
    assert [c.sound for _, c in slow if c.sound is not None][:1] == [Sound.HAZARD]
    assert not [c for _, c in slow if c.sound is Sound.ALIVE]


def test_a_ready_waiting_for_a_dwell_is_dropped_when_a_fault_begins():
    """Found by an audit (no test failed without it): "ready" pending behind a warning's dwell, then a fault: while
    the fault lasts the wearer hears the fault sound only, never the rising "all good"."""
    s = make(fault_repeat_s=5.0)
    assert s.update(0.0, hazard=False, fault=False, inference_ok=True, warning_pending=True) is None  # ready waits
    heard = []
    for k in range(1, 12):
        cue = s.update(k / 3, hazard=False, fault=True, inference_ok=False)
        heard += [cue.sound] if cue else []
    assert heard == [Sound.FAULT]


def test_pan_only_on_hazard_sounds():
    s = make()
    assert s.update(0.0, hazard=False, fault=False, inference_ok=True, pan=-0.8).pan == 0.0
    assert s.update(0.5, hazard=True, fault=False, inference_ok=True, pan=-0.8).pan == -0.8


def test_every_sound_needs_a_duration():
    with pytest.raises(ValueError):
        WarningScheduler(SchedulerSettings(), {Sound.HAZARD: 0.4})


def test_the_settle_never_comes_before_the_urgent_sound():
    s = make(hazard_repeat_s=2.0, escalate_after_s=10.0, urgent_after_s=40.0, settle_after_s=30.0)
    s.update(-1.0, hazard=False, fault=False, inference_ok=True)
    cues = drive(s, lambda t: {"hazard": True}, ticks=3 * 50)
    sounds = [(t, c.sound) for t, c in cues]
    assert [t for t, c in sounds if c is Sound.HAZARD and 10.0 < t < 30.0] == pytest.approx(list(range(11, 30)))
    urgent = [t for t, c in sounds if c is Sound.URGENT]
    assert 40.0 <= urgent[0] <= 41.0 + 1e-6  # settled as it turns urgent: the next repeat, 2 s after the last
    assert all(b - a == pytest.approx(2.0) for a, b in zip(urgent, urgent[1:]))
