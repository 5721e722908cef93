"""Where walkaid finds the files it ships (the warning sounds, the default models) and its cache.

The fixed layout keeps ``sounds/`` and ``models/`` at the top of the checkout, beside
``walkaid/``. A wheel carries copies of them inside the package, as ``walkaid/_shipped/sounds/``
and ``walkaid/_shipped/models/`` (``setup.py`` copies them when it builds), so an installed
walkaid needs no checkout. :func:`shipped_dir` looks, first hit wins, in:

1. ``$WALKAID_SOUNDS_DIR`` / ``$WALKAID_MODELS_DIR``, when set (an override for a site's own files);
2. the installed package, ``walkaid/_shipped/<name>/``;
3. the checkout, ``<name>/`` beside ``walkaid/`` (a clone, or an editable install).
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
SHIPPED = "_shipped"  # the folder inside the package that a wheel carries the shipped files in
SHIPPED_FOLDERS = ("sounds", "models")


def shipped_dir(name: str) -> Path:
    """The folder of shipped ``name`` files ("sounds" or "models"); a path that may not exist if none was found."""
    if name not in SHIPPED_FOLDERS:
        raise ValueError(f"{name!r}: the shipped folders are {', '.join(SHIPPED_FOLDERS)}")
    override = os.environ.get(f"WALKAID_{name.upper()}_DIR")
    if override:
        return Path(override)
    installed, checkout = PACKAGE_DIR / SHIPPED / name, PACKAGE_DIR.parent / name
    for candidate in (installed, checkout):
        if candidate.is_dir():
            return candidate
    return installed


def find_shipped_file(path: str | Path) -> Path:
    """``path`` as given when it exists here (or is absolute); else, for ``models/NAME`` or
    ``sounds/NAME``, the shipped copy (:func:`shipped_dir`), so ``walkaid run`` works from any
    folder. A path found nowhere is returned as given, for the caller's error message."""
    path = Path(path)
    try:  # a name too long, or under a folder that may not be searched: the caller's check says so
        if path.is_absolute() or path.exists():
            return path
        if len(path.parts) > 1 and path.parts[0] in SHIPPED_FOLDERS:
            candidate = shipped_dir(path.parts[0]).joinpath(*path.parts[1:])
            if candidate.exists():
                return candidate
    except OSError:
        pass
    return path


def override_note(path: str | Path) -> str:
    """For a message about a missing ``models/NAME`` or ``sounds/NAME``: where $WALKAID_<NAME>_DIR sent the
    search for the shipped copy, when it is set ("" otherwise): the variable moved it from the shipped files."""
    parts = Path(path).parts
    if Path(path).is_absolute() or len(parts) < 2 or parts[0] not in SHIPPED_FOLDERS:
        return ""
    variable = f"WALKAID_{parts[0].upper()}_DIR"
    override = os.environ.get(variable)
    return f" (${variable} is set: the shipped {parts[0]} are looked for in {override}, not those walkaid ships)" if override else ""


def shipped_or_given(text: str) -> str:
    """An argparse ``type`` for a file that may be a shipped one (``models/gonet-t.ckpt``): its path from here."""
    return str(find_shipped_file(text))


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/walkaid`` (default ``~/.cache/walkaid``); ``WALKAID_CACHE`` overrides both."""
    if os.environ.get("WALKAID_CACHE"):
        return Path(os.environ["WALKAID_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "walkaid"
