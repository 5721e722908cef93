"""Which warning sound to start, and when (a pure state machine fed with times; no I/O).

Priorities, highest first: **fault** (camera lost, model error) > **hazard** (and its urgent
form) > **status** (ready, recovered) > the optional **alive** tick. Sounds never overlap: a
higher priority interrupts whatever lower one is playing; a lower or equal one waits until
the current sound has ended (the scheduler knows every sound's duration).

A hazard plays as soon as the way becomes UNSAFE, repeats every ``hazard_repeat_s`` while it
stays unsafe, twice as often after ``escalate_after_s`` of UNSAFE time, and switches to the
distinct urgent sound after ``urgent_after_s`` of it; after ``settle_after_s`` of it (0 = never)
the urgent sound goes back to the ``hazard_repeat_s`` rhythm, so a wearer stopped at a wall is
still told, but not every second for minutes. A hazard that returns within ``cooldown_s``
of the all-clear continues the same episode (same repeat rhythm, its UNSAFE time keeps adding
up), so a flickering hazard cannot make the aid chatter, yet no warning is ever held back longer
than one repeat. Only UNSAFE time escalates: the clear spells of a flickering episode do not, so
a return after a short alarm starts with the hazard sound, not "stop".

"ready" plays once, after the first successful inference; "recovered" when a fault clears
after that. Neither plays while the way is unsafe or a warning is pending (the loop says so),
and a hazard sound makes them moot (it says as much: the aid works), so a rising "good news"
sound never follows a warning, nor comes just before one. While
a fault lasts the fault sound repeats every ``fault_repeat_s``. A tick whose decision is stale
(``decision_fresh`` false: camera lost, model error, too slow) plays no hazard sound, but the
state it holds counts (its UNSAFE time escalates); a tick with a fresh decision warns as usual,
between the fault sounds, even while the fault lasts. So a lost sound output, or a model error
every few frames, never hides a hazard the good frames show.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Mapping

from walkaid.config import AudioConfig

_EPS_S = 1e-6
_AUDIO_DEFAULTS = AudioConfig()


class Sound(str, enum.Enum):
    """The warning sounds; the value is the WAV file's stem in ``sounds/``."""

    READY = "ready"
    HAZARD = "hazard"
    URGENT = "urgent"
    FAULT = "fault"
    RECOVERED = "recovered"
    ALIVE = "alive"


HAZARD_SOUNDS = (Sound.HAZARD.value, Sound.URGENT.value)  # the sounds that warn of what is ahead

PRIORITY: dict[Sound, int] = {
    Sound.FAULT: 3,
    Sound.HAZARD: 2,
    Sound.URGENT: 2,
    Sound.READY: 1,
    Sound.RECOVERED: 1,
    Sound.ALIVE: 0,
}


@dataclass(frozen=True)
class SchedulerSettings:
    """Timing of warnings, seconds; the defaults are :class:`walkaid.config.AudioConfig`'s (written once, there)."""

    hazard_repeat_s: float = _AUDIO_DEFAULTS.hazard_repeat_s
    escalate_after_s: float = _AUDIO_DEFAULTS.escalate_after_s
    urgent_after_s: float = _AUDIO_DEFAULTS.urgent_after_s
    settle_after_s: float = _AUDIO_DEFAULTS.settle_after_s
    cooldown_s: float = _AUDIO_DEFAULTS.cooldown_s
    fault_repeat_s: float = _AUDIO_DEFAULTS.fault_repeat_s
    alive_tick_s: float = _AUDIO_DEFAULTS.alive_tick_s

    @classmethod
    def from_config(cls, audio_config) -> "SchedulerSettings":
        """Take the timing fields of a :class:`walkaid.config.AudioConfig`."""
        return cls(**{name: getattr(audio_config, name) for name in cls.__dataclass_fields__})


@dataclass(frozen=True)
class Cue:
    """Start ``sound`` now (at ``start_s``), panned to ``pan`` in [-1 left, +1 right]."""

    sound: Sound
    start_s: float
    pan: float = 0.0
    interrupts: Sound | None = None


class WarningScheduler:
    """Call :meth:`update` once per loop tick; it returns the :class:`Cue` to start, or None."""

    def __init__(self, settings: SchedulerSettings, durations_s: Mapping[Sound, float]):
        missing = [s.value for s in Sound if s not in durations_s]
        if missing:
            raise ValueError(f"no duration for sounds: {', '.join(missing)}")
        self.settings = settings
        self.durations_s = dict(durations_s)
        self.playing: Sound | None = None
        self._busy_until_s = float("-inf")
        self._ready_done = False
        self._pending_status: Sound | None = None
        self.fault_active = False
        self._last_fault_sound_s: float | None = None
        self._episode_start_s: float | None = None
        self._clear_since_s: float | None = None
        self._unsafe_s = 0.0  # UNSAFE time of this episode before its current UNSAFE run
        self._unsafe_since_s: float | None = None  # when the current UNSAFE run began
        self._last_hazard_sound_s: float | None = None
        self._last_sound_s: float | None = None

    def hazard_interval_s(self, unsafe_for_s: float) -> float:
        """The repeat interval after ``unsafe_for_s`` seconds of UNSAFE time in one hazard episode."""
        s = self.settings
        settled = s.settle_after_s > 0 and unsafe_for_s + _EPS_S >= max(s.settle_after_s, s.urgent_after_s)
        if unsafe_for_s + _EPS_S >= s.escalate_after_s and not settled:
            return s.hazard_repeat_s / 2.0
        return s.hazard_repeat_s

    def update(self, now_s: float, *, hazard: bool, fault: bool, inference_ok: bool, pan: float = 0.0,
               decision_fresh: bool | None = None, warning_pending: bool = False) -> Cue | None:
        """Advance to ``now_s`` and decide.

        ``hazard``: the hysteresis says UNSAFE. ``fault``: the aid is in a fault (camera lost,
        model error, too slow, sound output lost or slow; debounced, so it outlasts its problem).
        ``decision_fresh``: this tick's ``hazard`` comes from a good frame inferred in time
        (default: ``not fault``). ``inference_ok``: an inference succeeded this tick (for
        "ready"). ``warning_pending``: SAFE, but a warning's dwell is running: "ready" and
        "recovered" wait. ``pan``: where the hazard is, -1 left .. +1 right (0 when the cue is off).
        """
        fresh = not fault if decision_fresh is None else decision_fresh
        if self.playing is not None and now_s + _EPS_S >= self._busy_until_s:
            self.playing = None
        wanted: list[Sound] = []

        # Faults first: they silence hazard logic (its input is stale) and arm "recovered".
        if fault:
            if not self.fault_active:
                self.fault_active = True
                self._last_fault_sound_s = None
                self._pending_status = None
            if self._last_fault_sound_s is None or now_s - self._last_fault_sound_s + _EPS_S >= self.settings.fault_repeat_s:
                wanted.append(Sound.FAULT)
        else:
            if self.fault_active:
                self.fault_active = False
                if self._ready_done:
                    self._pending_status = Sound.RECOVERED
            if inference_ok and not self._ready_done:
                self._ready_done = True
                self._pending_status = Sound.READY
        hazard_sound = self._hazard_due(now_s, hazard, fresh)
        if hazard_sound is not None:
            wanted.append(hazard_sound)
        if self._pending_status is not None and not hazard and not warning_pending:
            wanted.append(self._pending_status)
        if self._alive_due(now_s, fault):
            wanted.append(Sound.ALIVE)
        if not wanted:
            return None

        best = max(wanted, key=PRIORITY.__getitem__)
        if self.playing is not None and PRIORITY[best] <= PRIORITY[self.playing]:
            return None  # no overlap: it stays due and is decided again next tick
        cue = Cue(best, now_s, pan if best in (Sound.HAZARD, Sound.URGENT) else 0.0, self.playing)
        self._started(cue)
        return cue

    def _hazard_due(self, now_s: float, hazard: bool, fresh: bool = True) -> Sound | None:
        s = self.settings
        if not hazard:
            if self._unsafe_since_s is not None:
                self._unsafe_s += now_s - self._unsafe_since_s
                self._unsafe_since_s = None
            if self._episode_start_s is not None:
                if self._clear_since_s is None:
                    self._clear_since_s = now_s
                if now_s - self._clear_since_s + _EPS_S >= s.cooldown_s:
                    self._episode_start_s = self._clear_since_s = None
            return None
        if self._episode_start_s is None:
            self._episode_start_s = now_s
            self._last_hazard_sound_s = None
            self._unsafe_s = 0.0
        if self._unsafe_since_s is None:
            self._unsafe_since_s = now_s
        self._clear_since_s = None
        if not fresh:  # the held state says UNSAFE: its time counts, but a stale tick sounds nothing
            return None
        unsafe_for_s = self._unsafe_s + now_s - self._unsafe_since_s
        if self._last_hazard_sound_s is not None:
            due_s = self._last_hazard_sound_s + self.hazard_interval_s(unsafe_for_s)
            if now_s + _EPS_S < due_s:
                return None
        return Sound.URGENT if unsafe_for_s + _EPS_S >= s.urgent_after_s else Sound.HAZARD

    def _alive_due(self, now_s: float, fault: bool) -> bool:
        every_s = self.settings.alive_tick_s
        if every_s <= 0 or fault or not self._ready_done or self._episode_start_s is not None:
            return False
        return self._last_sound_s is None or now_s - self._last_sound_s + _EPS_S >= every_s

    def _started(self, cue: Cue) -> None:
        self.playing = cue.sound
        self._busy_until_s = cue.start_s + self.durations_s[cue.sound]
        self._last_sound_s = cue.start_s
        if cue.sound is Sound.FAULT:
            self._last_fault_sound_s = cue.start_s
        elif cue.sound in (Sound.HAZARD, Sound.URGENT):
            self._last_hazard_sound_s = cue.start_s
            self._pending_status = None  # the warning itself says the aid works: no "good news" after it
            self._ready_done = True  # ... nor a "ready" once it has ended
        elif cue.sound is self._pending_status:
            self._pending_status = None
