"""Values as plain JSON: what results.json, summary.json and the event log write.

NaN and infinity become null (JSON has neither, and a reader should see "not measured", not a
number), numpy scalars and arrays become Python numbers and lists, enums their value, tuples
lists, keys json can write; floats are rounded to ``digits`` places where that is asked for.
"""

from __future__ import annotations

import enum
import math
from typing import Any


def json_safe(value: Any, digits: int | None = None) -> Any:
    if isinstance(value, dict):
        return {_key(k): json_safe(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v, digits) for v in value]
    if isinstance(value, enum.Enum):
        return json_safe(value.value, digits)
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return json_safe(value.tolist(), digits)
    if isinstance(value, float):
        if not math.isfinite(value):
            return None
        return value if digits is None else round(value, digits)
    return value


def _key(key: Any) -> Any:
    """A dict key json can write: a string, a whole number or a bool as they are (json spells them), an
    enum by its value, a finite numpy number as a number; anything else (a float, a tuple, a path) as str()."""
    if isinstance(key, enum.Enum):
        return _key(key.value)
    if hasattr(key, "item") and hasattr(key, "dtype"):
        key = key.item()
    return key if isinstance(key, (str, int)) or key is None else str(key)
