import enum
import json
import math

import numpy as np

from walkaid.jsonsafe import json_safe


class Colour(str, enum.Enum):
    RED = "red"


def test_values_become_plain_json_and_nothing_not_finite_survives():
    value = {1: (math.nan, np.float32(0.5), np.int64(3)), "a": np.array([1.0, np.inf]), "c": Colour.RED,
             "b": np.bool_(True), "n": None, "s": "x", "f": -math.inf}
    out = json_safe(value)
    assert type(out[1][2]) is int and type(out["b"]) is bool
    written = json.loads(json.dumps(out, allow_nan=False))  # strict JSON
    assert written == {"1": [None, 0.5, 3], "a": [1.0, None], "c": "red", "b": True, "n": None, "s": "x", "f": None}


def test_floats_are_rounded_only_when_asked():
    assert json_safe({"x": [1.23456789, np.float64(2.000049)]}, digits=4) == {"x": [1.2346, 2.0]}
    assert json_safe(1.23456789) == 1.23456789
    assert json_safe(7, digits=1) == 7  # integers stay whole


def test_enum_values_and_keys_are_made_safe_as_well():
    class Level(float, enum.Enum):
        UNKNOWN = math.nan

    assert json_safe({"level": Level.UNKNOWN}) == {"level": None}  # a NaN inside an enum is not let through
    assert json.dumps(json_safe({Colour.RED: 1, np.int64(2): 3, 4: 5})) == '{"red": 1, "2": 3, "4": 5}'
