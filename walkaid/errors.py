"""The one exception type that reaches the user as a sentence rather than a traceback."""


class UserError(Exception):
    """A problem the user can fix: a wrong file, value, path or config key.

    The CLI prints the message as one line (``walkaid: error: ...``) and exits with code 2.
    Say what is wrong and what is allowed, e.g.
    ``raise UserError(f"{path}: no telemetry.csv (a recorded walk needs one)")``.
    """

    exit_code = 2


def utf8_path(path) -> str:
    """``str(path)``, or a UserError if the name is not valid UTF-8 (OpenCV crashes on such a name)."""
    text = str(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        shown = text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
        raise UserError(f"{shown!r} is not valid UTF-8: walkaid reads only UTF-8 names; rename the file or folder") from None
    return text


def require_folder(path, expected: str):
    """``path`` as a Path, or a UserError when it is a file or missing; ``expected`` says what it should hold."""
    from pathlib import Path

    path = Path(path)
    if not path.is_dir():
        what = "a file, not a folder" if path.exists() else "no such folder"
        raise UserError(f"{path}: {what} (expected {expected})")
    return path


def finite_float(text: str) -> float:
    """An argparse ``type``: a number, refused if it is nan or infinite (``float`` takes both)."""
    import argparse
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) or SIGTERM: the command stops cleanly and exits ``128 + signal number``.

    A KeyboardInterrupt, so code that already handles Ctrl-C handles SIGTERM the same way.
    """

    def __init__(self, signum: int):
        import signal

        self.signum = signum
        self.signal_name = signal.Signals(signum).name
        self.exit_code = 128 + signum
        super().__init__(f"interrupted ({self.signal_name})")
