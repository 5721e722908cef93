"""The one rule for outputs: walkaid never writes over what is already there.

A command that creates a walk, a dataset, a training run or a table refuses an output path
that exists and is a file or a non-empty folder (:func:`require_empty_dir`); one that writes a
single file (a model, a snippet, a picture, a benchmark's JSON) refuses a file that exists,
unless the command has ``--force`` and it was given (:func:`require_new_file`). Either way it is
one line naming the path and what to do instead, said before any long work. Nothing is deleted
or overwritten because of a wrong path.

A file a command writes in one go (a checkpoint, a model, a snippet, a results table, a run's
JSON) it writes whole (:func:`atomic_file`): under a hidden, unique name beside the target,
renamed into place only once complete, so a stopped or failed write leaves the old file as it
was and no half-written one. Streams (videos, event logs, training logs) are written as they come.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from walkaid.errors import UserError


def is_empty_or_missing(path: str | Path) -> bool:
    """True when ``path`` does not exist or is an empty folder."""
    path = Path(path)
    return not path.exists() or (path.is_dir() and not any(path.iterdir()))


def require_empty_dir(path: str | Path, what_to_do: str, flag: str | None = None) -> Path:
    """``path`` as a Path, or a :class:`UserError` when it exists and is not an empty folder.

    ``what_to_do`` ends the message in brackets (e.g. "pick a new --out; nothing is
    overwritten"); ``flag`` (e.g. "--out") is named before the path when the user typed it.
    """
    path = Path(path)
    if not is_empty_or_missing(path):
        named = f"{flag} {path}" if flag else str(path)
        if not path.is_dir():  # an empty file is not "not empty", and --resume or a new name means nothing for it
            raise UserError(f"{named}: is a file, not a folder (name a new or empty folder; the file is left as it is)")
        raise UserError(f"{named}: already exists and is not empty ({what_to_do})")
    return path


def require_new_file(path: str | Path, flag: str = "--out", *, force: bool | None = None) -> Path:
    """``path`` as a Path, or a :class:`UserError` when it cannot be written as a new file.

    ``force`` is None for a command without ``--force``; False or True is whether it was
    given. The folder the file goes in may be missing (the writer makes it) but must be one
    that can be made and written into.
    """
    if str(path).endswith(("/", os.sep)):  # Path() drops it, open() does not: refused now, not after the work
        raise UserError(f"{flag} {path}: ends in '/', a folder's name; name the file to write")
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{flag} {path}: is a folder; name the file to write in it")
    if (path.exists() or path.is_symlink()) and not force:  # a dangling link, too: writing would follow it
        hint = "use --force to replace it" if force is False else "name a new file"
        raise UserError(f"{flag} {path}: already exists (nothing is written over; {hint})")
    check_writable_dir(path.parent, flag=f"{flag} {path}: its folder")
    return path


def check_writable_dir(path: str | Path, flag: str = "--out") -> Path:
    """``path`` as a Path, or a :class:`UserError` when no folder could be made or written there.

    Nothing is left behind (an empty folder is made and removed at once, to be sure): a command
    checks its output folder before any long work (so that a wrong path costs a line, not an hour
    of results) and makes it when it writes.
    """
    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise UserError(f"{flag} {path}: is a file, not a folder")
        existing = path
        while not existing.exists():  # the first ancestor that exists must be a folder we may write into
            existing = existing.parent
    except OSError as exc:  # e.g. a folder on the way that may not be searched
        raise UserError(f"{flag} {path}: cannot be reached ({exc.strerror or exc})") from None
    if not existing.is_dir():
        raise UserError(f"{flag} {path}: cannot be made, {existing} is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UserError(f"{flag} {path}: cannot write into {existing} (permission denied)")
    try:  # os.access says yes to root everywhere: a read-only disk, /proc or /sys answer only when tried
        probe = tempfile.mkdtemp(prefix=".walkaid-probe-", dir=existing)
    except OSError as exc:
        raise UserError(f"{flag} {path}: the system refuses new files and folders in {existing} ({exc.strerror or exc})") from None
    with contextlib.suppress(OSError):  # made, so writable; a folder that keeps what is made in it keeps this one
        os.rmdir(probe)
    return path


class NoSpaceError(UserError):
    """A disk without room for what is about to be written (:func:`require_free_space`)."""


def require_free_space(folder: str | Path, needed_bytes: int, what: str,
                       advice: str = "free some space or write elsewhere; nothing was written") -> None:
    """A :class:`UserError` when ``folder``'s disk has less than ``needed_bytes`` free; ``advice`` ends it.

    For writers that cannot fail cleanly on a full disk: torch.jit.save ends the process there
    (a C++ terminate no ``except`` catches), leaving its half-written file behind.
    """
    folder = Path(folder)
    existing = next((f for f in (folder, *folder.parents) if f.exists()), folder)  # the disk it will be made on
    try:
        free = shutil.disk_usage(existing).free
    except OSError:  # not measurable here (a special file system): the write itself will say
        return
    if free < needed_bytes:
        raise NoSpaceError(f"{folder}: {free / 1e6:.1f} MB free on its disk, {what} needs about {needed_bytes / 1e6:.1f} MB "
                        f"({advice})")


def make_dir(path: str | Path, flag: str = "--out") -> Path:
    """Create the folder ``path`` (and its parents), or one line saying why it cannot be."""
    path = check_writable_dir(path, flag)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{flag} {path}: cannot create the folder ({exc.strerror or exc})") from None
    return path


def _new_hidden_file(path: Path, suffix: str) -> Path:
    """Create ``.NAME.XXXXXXXX<suffix>`` beside ``path``, empty and new (never an existing file).

    Made by open(O_CREAT | O_EXCL, 0o666), so the kernel gives it the mode of any new file under
    the umask (tempfile.mkstemp makes 0600; reading the umask means setting it, which races with
    the threads that create files meanwhile).
    """
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}{suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{path.parent}: no free name for a temporary file beside {path.name}")


@contextlib.contextmanager
def atomic_file(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; what the block writes there replaces ``path`` when it ends.

    The temporary file (``.NAME.XXXXXXXX.tmp`` in ``path``'s folder) is hidden and unique, so no
    user's file and no second writer shares its name, and it has the mode of a file made by
    open(). It is synced and renamed over ``path`` with os.replace (atomic on one file system).
    If the block raises, it is removed, ``path`` keeps its old content, and the exception
    propagates; an OSError that names no file (a full disk: "No space left on device") is given
    ``path``'s name, so the one line the user reads says which file was not written.
    ``suffix`` ends the name: ".npz" for np.savez, which adds one otherwise.
    """
    path = Path(path)
    tmp = _new_hidden_file(path, suffix)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)  # the content reaches the disk before the rename does
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):  # the write's own error is the one to report
            tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through :func:`atomic_file`."""
    with atomic_file(path) as tmp:
        tmp.write_text(text)
