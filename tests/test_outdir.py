"""The one rule for output folders: missing or empty is fine, anything else is refused and left alone."""

import pytest

from walkaid.errors import UserError
from walkaid.outdir import require_empty_dir


def test_a_missing_or_empty_folder_is_accepted(tmp_path):
    assert require_empty_dir(tmp_path / "new", "x") == tmp_path / "new"
    (tmp_path / "empty").mkdir()
    assert require_empty_dir(str(tmp_path / "empty"), "x") == tmp_path / "empty"


def test_a_folder_with_something_in_it_or_a_file_is_refused_and_kept(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "mine.txt").write_text("keep")
    with pytest.raises(UserError, match=r"^--out .*full: already exists and is not empty \(pick a new --out\)$"):
        require_empty_dir(tmp_path / "full", "pick a new --out", flag="--out")
    (tmp_path / "file").write_text("keep")
    with pytest.raises(UserError, match=r"^--out .*file: is a file, not a folder \(name a new or empty folder; the file is left as it is\)$"):
        require_empty_dir(tmp_path / "file", "choose a new --out, or --resume it", flag="--out")
    (tmp_path / "empty-file").touch()  # was "already exists and is not empty"
    with pytest.raises(UserError, match=r"empty-file: is a file, not a folder"):
        require_empty_dir(tmp_path / "empty-file", "x")
    assert (tmp_path / "full" / "mine.txt").read_text() == (tmp_path / "file").read_text() == "keep"


@pytest.mark.parametrize("argv", [
    ["simulate", "--out", "{out}", "--seconds", "1"],
    ["dataset", "build", "--walks", "w", "--out", "{out}"],
])
def test_commands_refuse_a_full_output_folder_with_one_line(tmp_path, capsys, argv):
    from walkaid.cli import main

    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    assert main([a.format(out=out) for a in argv]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("walkaid: error:")]
    assert len(errors) == 1 and "already exists and is not empty" in errors[0]
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]


def test_check_writable_dir_names_what_is_in_the_way_and_creates_nothing(tmp_path):
    from walkaid.outdir import check_writable_dir

    (tmp_path / "a-file").write_text("kept")
    assert check_writable_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()
    with pytest.raises(UserError, match="is a file, not a folder"):
        check_writable_dir(tmp_path / "a-file")
    with pytest.raises(UserError, match="cannot be made, .*a-file is a file"):
        check_writable_dir(tmp_path / "a-file" / "sub", flag="--work")
    assert (tmp_path / "a-file").read_text() == "kept"


def test_a_folder_the_system_refuses_is_found_before_the_work_not_after(tmp_path, monkeypatch):
    """os.access says yes to root on a read-only disk, in /proc and /sys: the folder is tried, and nothing stays."""
    import errno
    import tempfile

    from walkaid.outdir import check_writable_dir

    with pytest.raises(UserError, match=r"^--out /proc/walkaid-test/x: (the system refuses new files and folders in|cannot write into) /proc"):
        check_writable_dir("/proc/walkaid-test/x")
    assert check_writable_dir(tmp_path / "fine") == tmp_path / "fine" and list(tmp_path.iterdir()) == []

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkdtemp", read_only)
    with pytest.raises(UserError, match=rf"^--out {tmp_path}/r: the system refuses new files and folders in {tmp_path} \(Read-only file system\)$"):
        check_writable_dir(tmp_path / "r")


def test_a_single_output_file_must_be_new_unless_forced(tmp_path):
    from walkaid.outdir import require_new_file

    assert require_new_file(str(tmp_path / "new" / "m.pt")) == tmp_path / "new" / "m.pt"  # its folder is made later
    assert not (tmp_path / "new").exists()
    old = tmp_path / "old.yaml"
    old.write_text("mine")
    with pytest.raises(UserError, match=r"^--out .*old.yaml: already exists \(nothing is written over; name a new file\)$"):
        require_new_file(old)  # a command without --force
    with pytest.raises(UserError, match=r"^--json .*old.yaml: already exists \(.*use --force to replace it\)$"):
        require_new_file(old, "--json", force=False)
    assert require_new_file(old, force=True) == old
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")  # writing would follow it
    with pytest.raises(UserError, match="already exists"):
        require_new_file(tmp_path / "dangling")
    with pytest.raises(UserError, match="is a folder; name the file to write in it"):
        require_new_file(tmp_path, force=True)
    with pytest.raises(UserError, match=r"^--out .*old.yaml/x.pt: its folder .*old.yaml: is a file, not a folder$"):
        require_new_file(old / "x.pt")
    assert old.read_text() == "mine"


def test_a_checkpoint_is_an_ordinary_file_not_owner_only(tmp_path):
    """tempfile.mkstemp makes 0600 files; a checkpoint written through it must get the umask's mode."""
    import os

    from walkaid.checkpoint import save_checkpoint

    old = os.umask(0o022)
    try:
        path = save_checkpoint(tmp_path / "x.ckpt", stage="test", nets={})
    finally:
        os.umask(old)
    assert os.stat(path).st_mode & 0o777 == 0o644



def test_an_atomic_write_leaves_files_named_like_its_temporary_file_alone(tmp_path):
    """Each writer used to have its own fixed temporary name (OUT.tmp, .OUT.tmp): a user's file by that name was lost."""
    from walkaid.outdir import atomic_file, atomic_write_text

    target = tmp_path / "out.yaml"
    for name in ("out.yaml.tmp", ".out.yaml.tmp", "out.tmp"):
        (tmp_path / name).write_text("mine")
    atomic_write_text(target, "old")
    with atomic_file(target) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".out.yaml.") and tmp.name.endswith(".tmp")
        tmp.write_text("new")
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.yaml.tmp", "out.tmp", "out.yaml", "out.yaml.tmp"]
    assert all((tmp_path / name).read_text() == "mine" for name in ("out.yaml.tmp", ".out.yaml.tmp", "out.tmp"))


def test_a_failed_atomic_write_keeps_the_old_file_and_leaves_no_temporary_file(tmp_path):
    from walkaid.outdir import atomic_file, atomic_write_text

    target = tmp_path / "results.json"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_file(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk full")
    with pytest.raises(UnicodeEncodeError):  # fails after the file is opened
        atomic_write_text(target, "\ud800")
    with pytest.raises(KeyboardInterrupt):
        with atomic_file(tmp_path / "new.json") as tmp:
            raise KeyboardInterrupt
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]


def test_two_atomic_writes_of_one_file_do_not_share_a_temporary_file(tmp_path):
    from walkaid.outdir import atomic_file

    with atomic_file(tmp_path / "x.npz", suffix=".npz") as first, atomic_file(tmp_path / "x.npz", suffix=".npz") as second:
        assert first != second and first.suffix == second.suffix == ".npz"
        first.write_text("first")
        second.write_text("second")
    assert (tmp_path / "x.npz").read_text() == "first"  # the last to finish wins, whole
    assert [p.name for p in tmp_path.iterdir()] == ["x.npz"]


def test_an_atomically_written_file_is_an_ordinary_file_not_owner_only(tmp_path):
    """tempfile.mkstemp makes 0600 files; what replaces the target must get the umask's mode, as open() gives."""
    import os

    from walkaid.outdir import atomic_write_text

    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "x.json", "{}")
    finally:
        os.umask(old)
    assert os.stat(tmp_path / "x.json").st_mode & 0o777 == 0o644


def test_an_atomic_write_does_not_touch_the_umask(tmp_path, monkeypatch):
    """Reading the umask means setting it for a moment: a file another thread made then (the event log's) was world-writable."""
    import os

    from walkaid.outdir import atomic_write_text

    old = os.umask(0o022)
    os.umask(old)

    def no_umask(mask):
        raise AssertionError("os.umask called while other threads may be creating files")

    monkeypatch.setattr(os, "umask", no_umask)
    atomic_write_text(tmp_path / "a.txt", "x")
    monkeypatch.undo()
    assert (tmp_path / "a.txt").read_text() == "x"
    assert os.stat(tmp_path / "a.txt").st_mode & 0o777 == 0o666 & ~old


def test_np_savez_through_an_atomic_file_leaves_only_the_target(tmp_path):
    """np.savez adds .npz to a name without it: the suffix keeps it writing the temporary file itself."""
    import numpy as np

    from walkaid.outdir import atomic_file

    with atomic_file(tmp_path / "trace.npz", suffix=".tmp.npz") as tmp:
        np.savez(tmp, p=np.arange(3))
    assert [p.name for p in tmp_path.iterdir()] == ["trace.npz"]
    assert np.load(tmp_path / "trace.npz")["p"].tolist() == [0, 1, 2]


def test_a_full_disk_names_the_file_that_was_not_written(tmp_path, capsys, monkeypatch):
    """write() on a full disk raises ENOSPC naming no file: the user's one line must say which one."""
    import errno
    import os

    from walkaid import cli
    from walkaid.outdir import atomic_file

    target = tmp_path / "results.json"
    target.write_text("old")
    with pytest.raises(OSError) as failed:
        with atomic_file(target) as tmp:
            tmp.write_text("half")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert (failed.value.errno, failed.value.filename) == (errno.ENOSPC, str(target))
    with pytest.raises(OSError) as named:  # an error that names its file keeps it
        with atomic_file(target):
            raise OSError(errno.EACCES, os.strerror(errno.EACCES), "/elsewhere")
    assert named.value.filename == "/elsewhere"
    assert target.read_text() == "old"

    def full_disk(path, text):
        with atomic_file(path) as tmp:
            tmp.write_text(text[: len(text) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr("walkaid.data.walk_writer.atomic_write_text", full_disk)
    out = tmp_path / "walk"
    assert cli.main(["simulate", "--seconds", "1", "--out", str(out)]) == 2
    assert capsys.readouterr().err == f"walkaid: error: {out / 'walk.yaml'}: No space left on device (-v shows where)\n"
    assert not (out / "walk.yaml").exists()
