"""The warning sounds, checked by analysis: pitch, harmonics, envelopes, distinct rhythms, determinism."""

import importlib.util
import wave
from pathlib import Path

import numpy as np
import pytest

from walkaid.resources import shipped_dir
from walkaid.runtime.sounds import SoundBank
from walkaid.runtime.scheduler import Sound

SOUNDS_DIR = shipped_dir("sounds")  # the checkout's sounds/ when the tests run from a clone

RATE = 44100


def load(name):
    with wave.open(str(SOUNDS_DIR / f"{name}.wav")) as w:
        assert (w.getnchannels(), w.getsampwidth(), w.getframerate()) == (1, 2, RATE)
        return np.frombuffer(w.readframes(w.getnframes()), "<i2").astype(np.float64) / 32767


def spectrum(x):
    magnitude = np.abs(np.fft.rfft(x * np.hanning(len(x)), n=1 << 17))
    return np.fft.rfftfreq(1 << 17, 1 / RATE), magnitude


def pulse_onsets(x, threshold=0.05):
    """Start times (s) of the sound's pulses, from a 5 ms RMS envelope."""
    hop = int(0.005 * RATE)
    rms = np.sqrt([np.mean(x[i:i + hop] ** 2) for i in range(0, len(x) - hop, hop)])
    on = rms > threshold * rms.max()
    return [i * hop / RATE for i in np.flatnonzero(on[1:] & ~on[:-1]) + 1] + ([0.0] if on[0] else [])


@pytest.mark.parametrize("sound", list(Sound))
def test_fundamental_in_alarm_band_with_harmonics_and_nothing_shrill(sound):
    freqs, mag = spectrum(load(sound.value))
    power = mag ** 2
    fundamental = freqs[np.argmax(mag)]
    assert 500 <= fundamental <= 3000
    assert power[freqs > 6500].sum() / power.sum() < 1e-4  # not shrill
    # a harmonic at twice the fundamental carries real energy (not a pure sine)
    near_2f = (freqs > 1.9 * fundamental) & (freqs < 2.1 * fundamental)
    assert power[near_2f].sum() / power.sum() > 0.02


def _pulse_rms_db(x):
    """RMS level (dBFS) over the sound's pulses: 5 ms windows above a tenth of the loudest."""
    hop = int(0.005 * RATE)
    rms = np.sqrt([np.mean(x[i:i + hop] ** 2) for i in range(0, len(x) - hop, hop)])
    return 10 * np.log10(np.mean(rms[rms > 0.1 * rms.max()] ** 2))


def test_the_levels_rise_with_what_the_wearer_must_do():
    """Found by a helper: hazard was 0.7 dB above "ready", and urgent no louder than hazard."""
    level = {s: _pulse_rms_db(load(s.value)) for s in (Sound.READY, Sound.RECOVERED, Sound.HAZARD, Sound.URGENT)}
    assert level[Sound.HAZARD] >= max(level[Sound.READY], level[Sound.RECOVERED]) + 2.0
    assert level[Sound.URGENT] >= level[Sound.HAZARD] + 2.0


@pytest.mark.parametrize("sound", list(Sound))
def test_soft_attack_and_release_no_clicks(sound):
    x = load(sound.value)
    peak = np.abs(x).max()
    assert 0.1 <= peak <= 0.85
    first_ms, last_ms = np.abs(x[: int(0.002 * RATE)]).max(), np.abs(x[-int(0.002 * RATE):]).max()
    assert first_ms < 0.05 * peak and last_ms < 0.05 * peak
    # no sample-to-sample jump a speaker would click on
    assert np.abs(np.diff(x)).max() < 0.5 * peak
    assert len(x) / RATE <= 1.0  # short: a warning, not a melody


def test_each_meaning_has_a_distinct_rhythm_and_contour():
    onsets = {s: tuple(round(t, 2) for t in sorted(pulse_onsets(load(s.value)))) for s in Sound}
    assert len(set(onsets.values())) == len(onsets)  # no two share a rhythm
    assert len(onsets[Sound.HAZARD]) == 3 and len(onsets[Sound.URGENT]) == 5
    pitch = {s: [spectrum(seg)[0][np.argmax(spectrum(seg)[1])] for seg in segments(load(s.value), onsets[s])] for s in Sound}
    assert pitch[Sound.READY][-1] > pitch[Sound.READY][0]  # rising: good news
    assert pitch[Sound.RECOVERED] == sorted(pitch[Sound.RECOVERED])
    assert pitch[Sound.FAULT][-1] < pitch[Sound.FAULT][0]  # falling: something is wrong
    assert max(pitch[Sound.HAZARD]) - min(pitch[Sound.HAZARD]) < 20  # steady
    assert min(pitch[Sound.URGENT]) > max(pitch[Sound.HAZARD])  # urgent is higher


def segments(x, onsets):
    bounds = [int(t * RATE) for t in onsets] + [len(x)]
    return [x[a + int(0.02 * RATE):b - int(0.02 * RATE)] for a, b in zip(bounds, bounds[1:])]


def test_make_sounds_regenerates_the_committed_files_byte_for_byte(tmp_path):
    spec = importlib.util.spec_from_file_location("make_sounds", SOUNDS_DIR / "make_sounds.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for sound in Sound:
        module.write_wav(tmp_path / f"{sound.value}.wav", module.make(sound.value))
        assert (tmp_path / f"{sound.value}.wav").read_bytes() == (SOUNDS_DIR / f"{sound.value}.wav").read_bytes()


def test_a_missing_or_damaged_sound_file_is_made_from_its_signal(tmp_path, caplog):
    """Six different sounds even so: a plain beep for all would make a fault sound like a hazard."""
    from walkaid.runtime import tones

    (tmp_path / "fault.wav").write_bytes(b"not a wav")  # and the other five are missing
    bank = SoundBank(RATE, tmp_path)
    assert all(np.array_equal(bank.samples[sound], tones.make(sound.value, RATE)) for sound in Sound)
    assert len({bank.samples[sound].tobytes() for sound in Sound}) == len(Sound)
    assert "fault.wav" in caplog.text and "hazard.wav" in caplog.text


def test_a_sounds_dir_that_is_not_six_usable_sounds_is_refused_in_one_line(tmp_path, capsys):
    from walkaid.cli import main
    from walkaid.runtime.sounds import sound_problems

    for sound in Sound:
        (tmp_path / f"{sound.value}.wav").write_bytes((SOUNDS_DIR / f"{sound.value}.wav").read_bytes())
    assert sound_problems(tmp_path) == []
    (tmp_path / "alive.wav").unlink()
    _write_wav(tmp_path / "fault.wav", np.zeros(RATE // 2))  # silence would defeat the fault sound
    _write_wav(tmp_path / "hazard.wav", 0.5 * np.sin(np.arange(30 * RATE) * 0.1))  # 30 s would block every other
    assert sound_problems(tmp_path) == [
        "hazard.wav: 30.0 s long (at most 1.5 s: a sound holds up every other)",
        "fault.wav: not heard as a sound: RMS 0.000 of full scale over its loudest 50 ms between 150 and 6000 Hz, where the "
        "warnings are heard, at least 0.03 (a constant offset, a click or a tone outside that band gives almost none)",
        "alive.wav is missing",
    ]
    config = tmp_path.parent / f"{tmp_path.name}-care.yaml"
    config.write_text(f"audio:\n  sounds_dir: {tmp_path}\n")
    assert main(["config", "check", str(config)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"walkaid: config error: {config}:2: audio.sounds_dir")
    assert "alive.wav is missing" in err[0] and "all six warning sounds" in err[0]


def test_a_sound_nobody_would_hear_as_a_warning_is_refused(tmp_path):
    """Found by an audit: these passed as "audible" (a peak over 0.05) or crashed the check."""
    from walkaid.runtime.sounds import sound_problems

    for sound in Sound:
        (tmp_path / f"{sound.value}.wav").write_bytes((SOUNDS_DIR / f"{sound.value}.wav").read_bytes())
    t = np.arange(int(0.42 * RATE)) / RATE
    cases = {
        "a constant offset": (np.full(len(t), 0.5), "not heard as a sound: RMS 0.000"),
        "one click": (np.where(np.arange(len(t)) == 100, 1.0, 0.0), "not heard as a sound: RMS 0.01"),
        "a 21 kHz tone": (0.6 * np.sin(2 * np.pi * 21000 * t), "not heard as a sound: RMS 0.000"),
        "one sample": (np.array([0.9]), "0.0227 ms long (at least 30 ms is heard as a sound)"),
        "29.8 ms": (0.6 * np.sin(2 * np.pi * 988 * t[: int(0.0298 * RATE)]), "29.8 ms long (at least 30 ms"),
    }
    for what, (mono, problem) in cases.items():
        _write_wav(tmp_path / "hazard.wav", mono)
        assert sound_problems(tmp_path)[0].startswith(f"hazard.wav: {problem}"), what
    _write_wav(tmp_path / "ready.wav", 0.06 * np.sin(2 * np.pi * 660 * t))  # quiet, but a tone: heard
    _write_wav(tmp_path / "hazard.wav", 0.5 * np.sin(2 * np.pi * 988 * t))
    assert sound_problems(tmp_path) == []
    _write_wav(tmp_path / "hazard.wav", 0.06 * np.sin(2 * np.pi * 988 * t))  # heard, but no warning at the lowest volume
    assert sound_problems(tmp_path) == ["hazard.wav: too quiet for a warning (RMS 0.042 of full scale over its loudest 50 ms, "
                                        "at least 0.15: the shipped hazard.wav has more than twice that, so that the lowest "
                                        "volume is still heard)"]
    _write_wav(tmp_path / "hazard.wav", 0.5 * np.sin(2 * np.pi * 988 * t))
    header = bytearray((tmp_path / "hazard.wav").read_bytes())
    header[24:32] = bytes(8)  # a header that says 0 Hz (and 0 bytes a second)
    (tmp_path / "hazard.wav").write_bytes(bytes(header))
    assert sound_problems(tmp_path) == ["hazard.wav: a sample rate of 0 Hz (8000 to 192000 Hz)"]  # was a ZeroDivisionError
    _write_wav(tmp_path / "hazard.wav", 0.5 * np.sin(2 * np.pi * 988 * t))
    whole = (tmp_path / "hazard.wav").read_bytes()
    (tmp_path / "hazard.wav").write_bytes(whole[:1000])  # cut short: its header still says 0.42 s
    assert sound_problems(tmp_path) == ["hazard.wav: cut short: its header says 0.420 s, it holds 0.011 s"]
    (tmp_path / "hazard.wav").write_bytes(b"")
    assert sound_problems(tmp_path) == ["hazard.wav: not a whole WAV file (it ends before its header does: empty, or cut short)"]
    # found by a review: a damaged fmt chunk size made the wave module raise a bare RuntimeError, a crash before the fault sound
    damaged = bytearray(whole)
    damaged[16] = 0xFF
    (tmp_path / "hazard.wav").write_bytes(bytes(damaged))
    assert sound_problems(tmp_path)[0].startswith("hazard.wav: not a WAV file that can be read")
    # ... while whole files are taken: ffmpeg's to a pipe (sizes 0xFFFFFFFF) and one a frame short of its header
    piped = bytearray(whole)
    piped[4:8] = piped[40:44] = b"\xff" * 4
    (tmp_path / "hazard.wav").write_bytes(bytes(piped))
    assert sound_problems(tmp_path) == []
    (tmp_path / "hazard.wav").write_bytes(whole[:-2])
    assert sound_problems(tmp_path) == []


def test_the_shipped_sounds_pass_at_every_output_rate_and_a_sound_lost_at_a_low_one_is_refused(tmp_path):
    from walkaid.runtime.sounds import sound_problems

    for rate in (8000, 11025, 16000, 22050, 44100, 48000, 96000):
        assert sound_problems(SOUNDS_DIR, rate) == [], rate
    for sound in Sound:
        (tmp_path / f"{sound.value}.wav").write_bytes((SOUNDS_DIR / f"{sound.value}.wav").read_bytes())
    _write_wav(tmp_path / "hazard.wav", 0.6 * np.sin(2 * np.pi * 5000 * np.arange(int(0.42 * RATE)) / RATE))
    assert sound_problems(tmp_path, 44100) == []
    assert sound_problems(tmp_path, 8000)[0].startswith("hazard.wav: not heard as a sound played at 8000 Hz "
                                                        "(audio.sample_rate_hz): RMS 0.000 of full scale over its loudest 50 ms "
                                                        "between 150 and 4000 Hz")


def test_two_sounds_alike_are_refused_whatever_their_levels(tmp_path, caplog):
    from walkaid.runtime.sounds import sound_problems

    for sound in Sound:
        (tmp_path / f"{sound.value}.wav").write_bytes((SOUNDS_DIR / f"{sound.value}.wav").read_bytes())
    with wave.open(str(SOUNDS_DIR / "ready.wav")) as w:
        ready = np.frombuffer(w.readframes(w.getnframes()), "<i2").reshape(-1, w.getnchannels()).mean(1) / 32767
    _write_wav(tmp_path / "hazard.wav", 1.5 * ready)  # obstacles announced with the "ready" notes, louder
    _write_wav(tmp_path / "fault.wav", -np.concatenate([np.zeros(RATE // 50), ready]))  # inverted, 20 ms later
    assert sound_problems(tmp_path) == ["ready.wav, hazard.wav and fault.wav sound the same (the wearer could not tell "
                                        "their meanings apart)"]
    with caplog.at_level("WARNING"):
        bank = SoundBank(RATE, tmp_path)  # replay and tune play them all the same, and say so
    assert "ready.wav, hazard.wav and fault.wav sound the same" in caplog.text
    assert np.array_equal(bank.samples[Sound.URGENT], SoundBank(RATE).samples[Sound.URGENT])


def _write_wav(path, mono):
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(RATE)
        w.writeframes(np.round(np.clip(mono, -1, 1) * 32767).astype("<i2").tobytes())


def test_going_down_in_rate_leaves_no_folded_tones():
    """Found by an audit: urgent's 5272 Hz harmonic came out at 8 kHz as a 2728 Hz tone it does not have."""
    from walkaid.runtime.sounds import resample

    t = np.arange(RATE // 2) / RATE
    high = resample(0.5 * np.sin(2 * np.pi * 5272 * t), RATE, 8000)  # above 8 kHz's 4 kHz: nothing of it can be played
    assert len(high) == 4000 and np.sqrt(np.mean(high[200:-200] ** 2)) < 0.01
    low = resample(0.5 * np.sin(2 * np.pi * 988 * t), RATE, 8000)
    assert np.sqrt(np.mean(low[200:-200] ** 2)) == pytest.approx(0.5 / np.sqrt(2), rel=0.02)


def test_sound_bank_resamples_to_the_output_rate():
    """At 16 kHz each sound lasts as long and has the same pitch (dominant frequency) as at 44.1 kHz."""
    bank44, bank16 = SoundBank(44100), SoundBank(16000)

    def dominant_hz(x, rate):
        magnitude = np.abs(np.fft.rfft(x * np.hanning(len(x)), n=1 << 17))
        return np.fft.rfftfreq(1 << 17, 1 / rate)[np.argmax(magnitude)]

    for sound in Sound:
        assert bank16.durations_s[sound] == pytest.approx(bank44.durations_s[sound], abs=1e-3)
        assert dominant_hz(bank16.samples[sound], 16000) == pytest.approx(dominant_hz(bank44.samples[sound], 44100), abs=3.0)
