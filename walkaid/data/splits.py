"""Which frames go to train, val and test.

Splits are by building (no building in two splits: frames of one building look alike and
would leak); with fewer than three buildings, by walk; for trying one walk, by time.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from walkaid.errors import UserError


BUILD_REMEDY = "record more, or pass --split-by walk (3 walks or more) or --split-by time (each walk cut by time)"


def check_fractions(val_fraction: float, test_fraction: float) -> None:
    """One line when --val-fraction / --test-fraction cannot both be shares of the data."""
    if not (0 < val_fraction < 1 and 0 < test_fraction < 1 and val_fraction + test_fraction < 1):
        raise UserError(f"--val-fraction {val_fraction} and --test-fraction {test_fraction} must be in (0, 1) and sum below 1")


def assign_splits(
    units: Iterable[str], val_fraction: float, test_fraction: float, seed: int,
    unit: str = "building(s) or walk(s)", remedy: str = BUILD_REMEDY,
) -> dict[str, str]:
    """Deal units (buildings or walks) to train / val / test: at least one each, seeded.

    Raises UserError when the fractions are off or there are fewer than three units; ``unit``
    names them and ``remedy`` says what to do, in the words of the command that deals them.
    """
    check_fractions(val_fraction, test_fraction)
    names = sorted(set(units))
    if len(names) < 3:
        raise UserError(
            f"only {len(names)} {unit} ({', '.join(names) or 'none'}): train, val and test need 3; {remedy}"
        )
    order = [names[i] for i in np.random.default_rng(seed).permutation(len(names))]
    n_test = max(1, round(len(names) * test_fraction))
    n_val = max(1, round(len(names) * val_fraction))
    while len(names) - n_test - n_val < 1:
        if n_test >= n_val and n_test > 1:
            n_test -= 1
        else:
            n_val -= 1
    out = {name: "test" for name in order[:n_test]}
    out.update({name: "val" for name in order[n_test : n_test + n_val]})
    out.update({name: "train" for name in order[n_test + n_val :]})
    return out


def time_split_ranges(n: int, val_fraction: float, test_fraction: float) -> dict[str, tuple[int, int]]:
    """``--split-by time``: one walk cut into train, then val, then test frames (each non-empty)."""
    if n < 3:
        raise UserError(f"a walk of {n} frame(s) cannot be cut into train, val and test")
    n_test = max(1, round(n * test_fraction))
    n_val = max(1, round(n * val_fraction))
    n_train = max(1, n - n_val - n_test)
    n_val = n - n_train - n_test if n_train + n_val + n_test > n else n_val
    return {"train": (0, n_train), "val": (n_train, n_train + n_val), "test": (n_train + n_val, n)}
