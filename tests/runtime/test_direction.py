import math

import pytest

from walkaid.runtime.direction import pan_from_energies, pan_gains


def test_pan_follows_where_the_residual_is():
    assert pan_from_energies((1.0, 0.0, 0.0)) == -1.0
    assert pan_from_energies((0.0, 0.0, 2.0)) == 1.0
    assert pan_from_energies((1.0, 5.0, 1.0)) == 0.0
    assert pan_from_energies((1.0, 1.0, 2.0)) == pytest.approx(0.25)
    assert pan_from_energies((2.0, 0.0, 0.0), strength=0.5) == -0.5


def test_pan_of_nothing_or_garbage_is_centred():
    assert pan_from_energies((0.0, 0.0, 0.0)) == 0.0
    assert pan_from_energies((float("nan"), 0.0, 1.0)) == 1.0
    assert pan_from_energies((-3.0, 0.0, 0.0)) == 0.0


def test_pan_law_is_constant_power_and_monotonic():
    previous_right = -1.0
    for i in range(21):
        pan = -1 + i / 10
        left, right = pan_gains(pan)
        assert left ** 2 + right ** 2 == pytest.approx(1.0)
        assert right >= previous_right
        previous_right = right
    assert pan_gains(-1.0) == pytest.approx((1.0, 0.0))
    assert pan_gains(0.0) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)))
