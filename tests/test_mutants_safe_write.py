"""The output policy of safe_write: which outputs are refused and with which words, the
bytes and permissions a written file gets, where its temporary lives and what happens to
it, stale temporaries of dead writers, and the one message for each operating-system
error. Every expected message is written out here; OS errors are simulated."""
import errno
import gc
import io
import os
import re
import stat
import subprocess
import sys
import types
import weakref
from pathlib import Path

import openpyxl
import pytest
from lxml.etree import SerialisationError

from coordfit.engine.errors import InputError
from coordfit.excel_addin.files import safe_write
from coordfit.excel_addin.files.safe_write import (
    STALE_SECONDS,
    TEMP_SUFFIX,
    check_output,
    make_folder,
    output_error,
    remove_stale_temporaries,
    same_file,
    save_workbook,
    workbook_bytes,
    write_all_atomically,
    write_atomically,
    write_text_atomically,
    writing_to,
)

DEAD_PID = 999999999  # above any pid_max: no process has it
REAL_OPEN, REAL_WRITE, REAL_REPLACE, REAL_FSYNC = os.open, os.write, os.replace, os.fsync

FULL = ("the disk is full: free some space (or choose another folder) and run again; "
        "nothing was written")
TOO_LONG = ("a name in this path is longer than the file system allows (255 characters): "
            "choose a shorter name")
EXISTS = "the output file exists already: choose another name or add --force"


def raise_(exc):
    def fail(*args, **kwargs):
        raise exc
    return fail


def temporaries(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.endswith(TEMP_SUFFIX))


# ---------------------------------------------------------------------- same_file
def test_one_path_spelled_two_ways_is_the_same_file_before_it_exists(tmp_path):
    """Equal resolved paths are the same file even when nothing exists there yet."""
    assert same_file(tmp_path / "a.txt", tmp_path / "." / "a.txt") is True
    assert same_file(str(tmp_path / "a.txt"), tmp_path / "b.txt") is False


def test_a_hard_link_is_the_same_file_and_another_file_is_not(tmp_path):
    """Two names of one file (a hard link) are the same file; two files are not."""
    (tmp_path / "a.txt").write_text("a")
    (tmp_path / "b.txt").write_text("a")
    os.link(tmp_path / "a.txt", tmp_path / "hard.txt")
    assert same_file(tmp_path / "hard.txt", tmp_path / "a.txt") is True
    assert same_file(tmp_path / "b.txt", tmp_path / "a.txt") is False


def test_an_existing_file_is_not_a_missing_one(tmp_path):
    """An existing output and a missing input (or the other way round) differ."""
    (tmp_path / "a.txt").write_text("a")
    assert same_file(tmp_path / "a.txt", tmp_path / "gone.txt") is False
    assert same_file(tmp_path / "gone.txt", tmp_path / "a.txt") is False


def test_a_path_that_cannot_be_examined_is_not_called_an_input(tmp_path):
    """A name too long to stat is not taken for the input: the message says it is too
    long."""
    (tmp_path / "in.csv").write_text("p,1,2,3\n")
    long = tmp_path / ("x" * 300)
    assert same_file(long, tmp_path / "in.csv") is False
    with pytest.raises(InputError) as e:
        check_output(long, inputs=[tmp_path / "in.csv"])
    assert str(e.value) == f"{long}: {TOO_LONG}"


# ---------------------------------------------------------------------- check_output
def test_an_input_is_refused_as_output_whatever_force_says(tmp_path):
    """The input itself, or another name of it, is refused, and the message names the
    input file."""
    src = tmp_path / "in.csv"
    src.write_text("p,1,2,3\n")
    os.link(src, tmp_path / "out.csv")
    for out in (src, tmp_path / "out.csv"):
        for force in (False, True):
            with pytest.raises(InputError) as e:
                check_output(str(out), inputs=[tmp_path / "other.csv", src], force=force)
            assert str(e.value) == (f"{out}: the output would overwrite the input file "
                                    "in.csv: choose another output name")
            assert e.value.source == str(out)


def test_missing_inputs_given_as_none_are_skipped(tmp_path):
    """An input slot left empty (None) refuses nothing; the output comes back as a
    Path."""
    out = check_output(str(tmp_path / "new.txt"), inputs=[None, tmp_path / "in.csv"])
    assert out == tmp_path / "new.txt" and isinstance(out, Path)


def test_an_existing_file_needs_force(tmp_path):
    """Without force an existing file is refused; with force it is accepted."""
    out = tmp_path / "r.txt"
    out.write_text("old")
    with pytest.raises(InputError) as e:
        check_output(out)
    assert str(e.value) == f"{out}: {EXISTS}"
    assert e.value.source == str(out)
    assert check_output(out, force=True) == out


def test_a_folder_is_refused_as_output(tmp_path):
    """A folder is never an output, even with force."""
    with pytest.raises(InputError) as e:
        check_output(tmp_path, force=True)
    assert str(e.value) == f"{tmp_path}: this is a folder: give a file name for the output"
    assert e.value.source == str(tmp_path)


def test_a_fifo_is_refused_as_output(tmp_path):
    """A FIFO is not a regular file: refused even with force."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(InputError) as e:
        check_output(fifo, force=True)
    assert str(e.value) == (f"{fifo}: this is not a regular file (a device, a FIFO or a "
                            "socket): coordfit writes only regular files; choose another "
                            "output name")
    assert e.value.source == str(fifo)


def test_an_output_below_a_file_is_refused_with_why(tmp_path):
    """An output whose folder is a file: the stat error becomes the 'part of this path is
    a file' message naming the output."""
    (tmp_path / "f.txt").write_text("x")
    out = tmp_path / "f.txt" / "r.txt"
    with pytest.raises(InputError) as e:
        check_output(out)
    assert str(e.value) == (f"{out}: a part of this path is a file, not a folder: choose "
                            "another output name")
    assert e.value.source == str(out)


# ---------------------------------------------------------------------- make_folder
def test_make_folder_makes_parents_and_accepts_an_existing_folder(tmp_path):
    """Nested folders are made in one call, and a second call is harmless."""
    target = tmp_path / "a" / "b" / "c"
    assert make_folder(str(target)) == target
    assert target.is_dir()
    assert make_folder(target) == target


def test_make_folder_where_a_part_is_a_file(tmp_path):
    """A file in the way (as the folder itself or as a parent) gives the folder
    message."""
    (tmp_path / "f.txt").write_text("x")
    for target in (tmp_path / "f.txt", tmp_path / "f.txt" / "sub"):
        with pytest.raises(InputError) as e:
            make_folder(target)
        assert str(e.value) == (f"{target}: a part of this path is a file, not a folder: "
                                "choose another output folder")
        assert e.value.source == str(target)


def test_make_folder_permission_denied_names_the_folder(tmp_path, monkeypatch):
    """Denied, the message names the folder that could not be made."""
    monkeypatch.setattr(Path, "mkdir", raise_(PermissionError(errno.EACCES,
                                                              "Permission denied")))
    target = tmp_path / "out"
    with pytest.raises(InputError) as e:
        make_folder(target)
    assert str(e.value) == (f"{target}: cannot write in the folder {target}: permission "
                            "denied; choose a folder you can write to")
    assert e.value.source == str(target)


def test_make_folder_in_a_place_without_new_folders(tmp_path, monkeypatch):
    """ENOENT while making a folder (/proc and the like) has its own message; another
    error (EIO) is named by the system's words."""
    target = tmp_path / "out"
    monkeypatch.setattr(Path, "mkdir", raise_(FileNotFoundError(errno.ENOENT, "No such")))
    with pytest.raises(InputError) as e:
        make_folder(target)
    assert str(e.value) == (f"{target}: this folder cannot be made here (the place does not "
                            "take new folders): choose another output folder")
    monkeypatch.setattr(Path, "mkdir", raise_(OSError(errno.EIO, "Input/output error")))
    with pytest.raises(InputError) as e:
        make_folder(target)
    assert str(e.value) == f"{target}: cannot write the folder (Input/output error)"


# ---------------------------------------------------------------------- output_error
OUT = Path("out") / "r.xlsx"
EFBIG_TAIL = ("would pass the file size limit of this system or process (ulimit -f): raise "
              "the limit or choose another place; nothing was written")
DENIED_TAIL = ": permission denied; choose a folder you can write to"


@pytest.mark.parametrize("exc, folder, reason", [
    (OSError(errno.ENOSPC, "No space left on device"), False, FULL),
    (OSError(errno.EDQUOT, "Disk quota exceeded"), False, FULL),
    (OSError(errno.EDQUOT, "Disk quota exceeded"), True, FULL),
    (OSError(errno.ENAMETOOLONG, "File name too long"), False, TOO_LONG),
    (OSError(errno.EFBIG, "File too large"), False, "the file " + EFBIG_TAIL),
    (OSError(errno.EFBIG, "File too large"), True, "the folder " + EFBIG_TAIL),
    (OSError(errno.EROFS, "Read-only file system"), False,
     "this place is read-only: cannot write the file here; choose a folder you can write to"),
    (OSError(errno.EROFS, "Read-only file system"), True,
     "this place is read-only: cannot write the folder here; choose a folder you can write "
     "to"),
    (OSError(errno.ENOTDIR, "Not a directory"), True,
     "a part of this path is a file, not a folder: choose another output folder"),
    (OSError(errno.EEXIST, "File exists"), True,
     "a part of this path is a file, not a folder: choose another output folder"),
    (OSError(errno.ENOTDIR, "Not a directory"), False,
     "a part of this path is a file, not a folder: choose another output name"),
    (OSError(errno.EEXIST, "File exists"), False, "cannot write the file (File exists)"),
    (PermissionError(errno.EACCES, "Permission denied"), False,
     "cannot write in the folder out" + DENIED_TAIL),
    (PermissionError(errno.EACCES, "Permission denied"), True,
     "cannot write in the folder out/r.xlsx" + DENIED_TAIL),
    (OSError(errno.ENOENT, "No such file or directory"), True,
     "this folder cannot be made here (the place does not take new folders): choose another "
     "output folder"),
    (OSError(errno.ENOENT, "No such file or directory"), False,
     "cannot write the file (No such file or directory)"),
    (OSError(errno.EIO, "Input/output error"), False, "cannot write the file (Input/output "
     "error)"),
    (OSError(errno.EIO, "Input/output error"), True, "cannot write the folder (Input/output "
     "error)"),
    (OSError("the drive was unplugged"), False, "cannot write the file (the drive was "
     "unplugged)"),
])
def test_each_os_error_has_one_message_naming_the_path(exc, folder, reason):
    """The message for each errno, as the user reads it, with the output as source."""
    err = output_error(exc, OUT, folder=folder)
    assert isinstance(err, InputError)
    assert err.reason == reason
    assert err.source == str(OUT)
    assert str(err) == f"{OUT}: {reason}"


def test_output_error_speaks_of_a_file_unless_told_folder():
    """By default the output is a file."""
    assert output_error(OSError(errno.EFBIG, "File too large"), OUT).reason == (
        "the file " + EFBIG_TAIL)


# ---------------------------------------------------------------------- stale temporaries
def test_checking_a_writer_does_not_signal_it(tmp_path):
    """The temporary of another live process stays, and that process keeps running (the
    check sends no signal)."""
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live = tmp_path / f".r.txt.{child.pid}.abcd{TEMP_SUFFIX}"
        live.write_bytes(b"x")
        assert remove_stale_temporaries(tmp_path / "r.txt") == []
        with pytest.raises(subprocess.TimeoutExpired):
            child.wait(timeout=0.3)
        assert live.exists()
    finally:
        child.kill()
        child.wait()


def test_temporaries_of_dead_writers_are_removed_and_returned(tmp_path):
    """A dead writer's temporary goes (and is returned); a live writer's (this process)
    and those of other targets stay."""
    dead = tmp_path / f".r.txt.{DEAD_PID}.abcd{TEMP_SUFFIX}"
    mine = tmp_path / f".r.txt.{os.getpid()}.ef01{TEMP_SUFFIX}"
    other = tmp_path / f".q.txt.{DEAD_PID}.abcd{TEMP_SUFFIX}"
    for p in (dead, mine, other):
        p.write_bytes(b"x")
    assert remove_stale_temporaries(str(tmp_path / "r.txt")) == [dead]
    assert temporaries(tmp_path) == sorted([mine.name, other.name])
    assert remove_stale_temporaries(tmp_path / "r.txt") == []


def test_relative_targets_look_in_the_working_folder(tmp_path, monkeypatch):
    """A bare file name's temporaries are looked for in the working folder."""
    monkeypatch.chdir(tmp_path)
    dead = Path(f".r.txt.{DEAD_PID}.abcd{TEMP_SUFFIX}")
    dead.write_bytes(b"x")
    assert remove_stale_temporaries("r.txt") == [dead]
    assert not dead.exists()


def test_a_writer_of_another_user_is_alive(tmp_path, monkeypatch):
    """A process that exists but may not be signalled (EPERM) is a live writer: its
    temporary stays."""
    live = tmp_path / f".r.txt.4242.abcd{TEMP_SUFFIX}"
    live.write_bytes(b"x")
    monkeypatch.setattr(os, "kill", raise_(PermissionError(errno.EPERM, "Not permitted")))
    assert remove_stale_temporaries(tmp_path / "r.txt") == []
    assert live.exists()


def _aged(path, seconds):
    t = 1_700_000_000
    path.write_bytes(b"x")
    os.utime(path, (t, t))
    return t + seconds


def test_a_temporary_without_a_process_id_goes_only_when_old(tmp_path, monkeypatch):
    """Without a process id in its name, a temporary is stale only when older than
    STALE_SECONDS (an hour): exactly an hour old it stays, a moment later it goes."""
    assert STALE_SECONDS == 3600
    tmp = tmp_path / f".r.txt.nopid.abcd{TEMP_SUFFIX}"
    for age, kept in ((0.0, True), (60.0, True), (3600.0, True), (3600.5, False)):
        now = _aged(tmp, age)
        monkeypatch.setattr(safe_write, "time", types.SimpleNamespace(
            time=lambda now=now: now))
        assert remove_stale_temporaries(tmp_path / "r.txt") == ([] if kept else [tmp])
        assert tmp.exists() is kept


def test_a_temporary_that_cannot_be_examined_stays(tmp_path):
    """A temporary without a process id whose age cannot be read (a dangling link)
    stays."""
    tmp = tmp_path / f".r.txt.nopid.abcd{TEMP_SUFFIX}"
    tmp.symlink_to(tmp_path / "nowhere")
    assert remove_stale_temporaries(tmp_path / "r.txt") == []
    assert tmp.is_symlink()


@pytest.mark.parametrize("name", ["r[1].txt", "r!.txt", "r*.txt", "r?.txt", "r].txt"])
def test_glob_characters_in_the_name_are_taken_literally(tmp_path, name):
    """A name with glob characters finds its own dead temporaries, and only those."""
    own = tmp_path / f".{name}.{DEAD_PID}.abcd{TEMP_SUFFIX}"
    own.write_bytes(b"x")
    others = [tmp_path / f".rb.txt.{DEAD_PID}.abcd{TEMP_SUFFIX}",
              tmp_path / f".r1.txt.{DEAD_PID}.abcd{TEMP_SUFFIX}"]
    for p in others:
        p.write_bytes(b"x")
    assert remove_stale_temporaries(tmp_path / name) == [own]
    assert temporaries(tmp_path) == sorted(p.name for p in others)


def test_a_write_clears_the_dead_writers_temporaries(tmp_path):
    """Writing the target removes the temporaries of dead writers of that target."""
    dead = tmp_path / f".r.txt.{DEAD_PID}.abcd{TEMP_SUFFIX}"
    dead.write_bytes(b"x")
    write_text_atomically(tmp_path / "r.txt", "new")
    assert os.listdir(tmp_path) == ["r.txt"]


# ---------------------------------------------------------------------- what is written
def test_text_is_written_as_utf8_with_line_endings_as_given(tmp_path):
    """The exact bytes: UTF-8, CR LF and LF kept as given, nothing else in the folder."""
    out = tmp_path / "r.txt"
    write_text_atomically(out, "Zürich\r\nα=1\n")
    assert out.read_bytes() == b"Z\xc3\xbcrich\r\n\xce\xb1=1\n"
    assert os.listdir(tmp_path) == ["r.txt"]


def test_binary_data_is_written_exactly(tmp_path):
    """Every byte value arrives unchanged (no text-mode translation)."""
    data = bytes(range(256)) * 3 + b"\n\r\n\x1a"
    write_atomically(tmp_path / "r.bin", data)
    assert (tmp_path / "r.bin").read_bytes() == data


def test_short_writes_are_continued_until_all_is_written(tmp_path, monkeypatch):
    """A system write that takes only 3 bytes at a time still gives the whole file."""
    calls = []

    def short(fd, data):
        calls.append(len(data))
        return REAL_WRITE(fd, bytes(data[:3]))

    monkeypatch.setattr(os, "write", short)
    write_atomically(tmp_path / "r.txt", b"0123456789")
    assert (tmp_path / "r.txt").read_bytes() == b"0123456789"
    assert calls == [10, 7, 4, 1]


def test_existing_text_output_is_kept_without_force_and_replaced_with_it(tmp_path):
    """write_text_atomically refuses an existing file by default and replaces it with
    force."""
    out = tmp_path / "r.txt"
    out.write_text("old")
    with pytest.raises(InputError) as e:
        write_text_atomically(out, "new")
    assert str(e.value) == f"{out}: {EXISTS}"
    assert out.read_text() == "old"
    write_text_atomically(out, "new", force=True)
    assert out.read_text() == "new"


def test_existing_binary_output_is_kept_without_force_and_replaced_with_it(tmp_path):
    """write_atomically and write_all_atomically follow the same force rule."""
    out = tmp_path / "r.bin"
    out.write_bytes(b"old")
    for write in (lambda **kw: write_atomically(out, b"new", **kw),
                  lambda **kw: write_all_atomically({out: b"new"}, **kw)):
        with pytest.raises(InputError) as e:
            write()
        assert str(e.value) == f"{out}: {EXISTS}"
        assert out.read_bytes() == b"old"
    write_atomically(out, b"new", force=True)
    assert out.read_bytes() == b"new"
    write_all_atomically({out: b"newer"}, force=True)
    assert out.read_bytes() == b"newer"


def test_writers_refuse_the_input_even_with_force(tmp_path):
    """The text, binary and group writers all refuse to overwrite an input."""
    src = tmp_path / "in.csv"
    src.write_text("p,1,2,3\n")
    expected = (f"{src}: the output would overwrite the input file in.csv: choose another "
                "output name")
    for write in (lambda: write_text_atomically(src, "x", force=True, inputs=[src]),
                  lambda: write_atomically(src, b"x", force=True, inputs=[src]),
                  lambda: write_all_atomically({src: b"x"}, force=True, inputs=[src])):
        with pytest.raises(InputError) as e:
            write()
        assert str(e.value) == expected
    assert src.read_text() == "p,1,2,3\n"


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002, 0o000, 0o027])
def test_a_new_output_gets_the_users_umask(tmp_path, umask):
    """The file's mode is 0o666 less the umask, like any new file of the user (not the
    0o600 of a private temporary)."""
    old = os.umask(umask)
    try:
        write_atomically(tmp_path / "r.txt", b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "r.txt").st_mode) == 0o666 & ~umask


def test_the_temporary_lives_beside_the_target_under_a_known_name(tmp_path, monkeypatch):
    """The temporary is '.<name>.<pid>.<8 hex digits>.coordfit-tmp' in the target's folder
    (not the working folder), renamed onto the target and not left behind."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    folder = tmp_path / "out"
    folder.mkdir()
    renames = []
    monkeypatch.setattr(os, "replace",
                        lambda src, dst: (renames.append((Path(src), Path(dst))),
                                          REAL_REPLACE(src, dst))[1])
    write_atomically(folder / "r.txt", b"x")
    [(src, dst)] = renames
    assert dst == folder / "r.txt"
    assert src.parent == folder
    assert re.fullmatch(rf"\.r\.txt\.{os.getpid()}\.[0-9a-f]{{8}}\.coordfit-tmp", src.name)
    assert os.listdir(folder) == ["r.txt"] and os.listdir(work) == []


def test_file_then_rename_then_folder_are_flushed(tmp_path, monkeypatch):
    """The temporary is fsynced before the rename and the folder after it."""
    paths, events = {}, []

    def tracking_open(path, flags, mode=0o777, **kw):
        fd = REAL_OPEN(path, flags, mode, **kw)
        paths[fd] = (Path(path), flags)
        return fd

    def tracking_fsync(fd):
        path, flags = paths[fd]
        kind = "temporary" if path.name.endswith(TEMP_SUFFIX) else str(path)
        events.append(("fsync", kind, flags & os.O_ACCMODE))
        return REAL_FSYNC(fd)

    monkeypatch.setattr(os, "open", tracking_open)
    monkeypatch.setattr(os, "fsync", tracking_fsync)
    monkeypatch.setattr(os, "replace", lambda src, dst: (events.append(("replace", str(dst))),
                                                         REAL_REPLACE(src, dst))[1])
    write_atomically(tmp_path / "r.txt", b"x")
    assert events == [("fsync", "temporary", os.O_WRONLY),
                      ("replace", str(tmp_path / "r.txt")),
                      ("fsync", str(tmp_path), os.O_RDONLY)]


def test_a_planted_temporary_name_is_never_followed(tmp_path, monkeypatch):
    """The temporary is created exclusively: a link planted under its name is not written
    through; the write fails with the system's words and the victim is untouched."""
    monkeypatch.setattr(safe_write, "secrets", types.SimpleNamespace(
        token_hex=lambda nbytes: "0badcafe"))
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    planted = tmp_path / f".r.txt.{os.getpid()}.0badcafe{TEMP_SUFFIX}"
    planted.symlink_to(victim)
    out = tmp_path / "r.txt"
    with pytest.raises(InputError) as e:
        write_text_atomically(out, "evil")
    assert str(e.value) == f"{out}: cannot write the file ({os.strerror(errno.EEXIST)})"
    assert victim.read_text() == "precious"
    assert not out.exists()


def test_a_symbolic_link_is_written_through_and_stays_a_link(tmp_path):
    """The link's target gets the content; the link itself is still a link."""
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    write_text_atomically(link, "new", force=True)
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_text() == "new"
    assert sorted(os.listdir(tmp_path)) == ["link.txt", "real.txt"]


def test_a_link_to_the_input_is_refused(tmp_path):
    """Writing through a link onto the input is the input: refused."""
    src = tmp_path / "in.csv"
    src.write_text("p,1,2,3\n")
    (tmp_path / "link.csv").symlink_to(src)
    with pytest.raises(InputError) as e:
        write_text_atomically(tmp_path / "link.csv", "x", force=True, inputs=[src])
    assert "would overwrite the input file in.csv" in str(e.value)
    assert src.read_text() == "p,1,2,3\n"


# ---------------------------------------------------------------------- write failures
def test_a_missing_folder_is_named(tmp_path):
    """A target in a folder that does not exist: the message names the folder."""
    out = tmp_path / "nope" / "r.txt"
    with pytest.raises(InputError) as e:
        write_text_atomically(out, "x")
    assert str(e.value) == (f"{out}: the folder {tmp_path / 'nope'} does not exist: create "
                            "it or choose another output name")
    assert e.value.source == str(out)


def _fail_temporary_open(exc):
    def failing(path, flags, mode=0o777, **kw):
        if str(path).endswith(TEMP_SUFFIX):
            raise exc
        return REAL_OPEN(path, flags, mode, **kw)
    return failing


def test_a_folder_that_takes_no_new_files_is_named(tmp_path, monkeypatch):
    """ENOENT on creating the temporary in an existing folder (/proc and the like)."""
    monkeypatch.setattr(os, "open", _fail_temporary_open(
        FileNotFoundError(errno.ENOENT, "No such file or directory")))
    out = tmp_path / "r.txt"
    with pytest.raises(InputError) as e:
        write_text_atomically(out, "x")
    assert str(e.value) == (f"{out}: the folder {tmp_path} does not take new files: choose "
                            "another folder")
    assert e.value.source == str(out)


def test_a_folder_without_write_permission_is_named(tmp_path, monkeypatch):
    """Permission denied on creating the temporary names the folder (not Excel)."""
    monkeypatch.setattr(os, "open", _fail_temporary_open(
        PermissionError(errno.EACCES, "Permission denied")))
    out = tmp_path / "r.txt"
    with pytest.raises(InputError) as e:
        write_text_atomically(out, "x")
    assert str(e.value) == (f"{out}: cannot write in the folder {tmp_path}: permission "
                            "denied; choose a folder you can write to")
    assert e.value.source == str(out)


def test_a_name_whose_temporary_is_too_long(tmp_path):
    """A 240-character name fits, but its temporary's name does not: the message names
    the target and why."""
    out = tmp_path / ("r" * 240)
    with pytest.raises(InputError) as e:
        write_text_atomically(out, "x")
    assert str(e.value) == f"{out}: {TOO_LONG}"
    assert e.value.source == str(out)
    assert os.listdir(tmp_path) == []


def test_a_file_size_limit_while_writing_keeps_the_old_file(tmp_path, monkeypatch):
    """EFBIG during the write: one message naming the target, the old content stays and
    the temporary is removed."""
    out = tmp_path / "r.txt"
    out.write_text("old")
    monkeypatch.setattr(os, "write", raise_(OSError(errno.EFBIG, "File too large")))
    with pytest.raises(InputError) as e:
        write_text_atomically(out, "new", force=True)
    assert str(e.value) == f"{out}: the file {EFBIG_TAIL}"
    assert e.value.source == str(out)
    assert out.read_text() == "old"
    assert os.listdir(tmp_path) == ["r.txt"]


def test_a_failing_flush_keeps_the_old_file(tmp_path, monkeypatch):
    """EIO on fsync: the system's words, the old file, no temporary."""
    out = tmp_path / "r.txt"
    out.write_text("old")
    monkeypatch.setattr(os, "fsync", raise_(OSError(errno.EIO, "Input/output error")))
    with pytest.raises(InputError) as e:
        write_text_atomically(out, "new", force=True)
    assert str(e.value) == f"{out}: cannot write the file (Input/output error)"
    assert out.read_text() == "old"
    assert os.listdir(tmp_path) == ["r.txt"]


def test_a_locked_target_asks_to_close_it_in_excel(tmp_path, monkeypatch):
    """Permission denied on the rename (Windows: the file is open in Excel) names the
    file as given, keeps the old content and removes the temporary."""
    monkeypatch.chdir(tmp_path)
    Path("r.xlsx").write_bytes(b"old")
    monkeypatch.setattr(os, "replace", raise_(PermissionError(errno.EACCES, "Denied")))
    with pytest.raises(InputError) as e:
        write_atomically("r.xlsx", b"new", force=True)
    assert str(e.value) == ("r.xlsx: cannot replace the file: close r.xlsx in Excel (or any "
                            "program that has it open) and run again")
    assert e.value.source == "r.xlsx"
    assert Path("r.xlsx").read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["r.xlsx"]


def test_another_rename_failure_gives_the_systems_words(tmp_path, monkeypatch):
    """EXDEV (or any other error) on the rename: the generic message naming the file."""
    out = tmp_path / "r.txt"
    monkeypatch.setattr(os, "replace", raise_(OSError(errno.EXDEV,
                                                      "Invalid cross-device link")))
    with pytest.raises(InputError) as e:
        write_text_atomically(out, "x")
    assert str(e.value) == f"{out}: cannot write the file (Invalid cross-device link)"
    assert e.value.source == str(out)
    assert os.listdir(tmp_path) == []


def test_files_that_belong_together_are_written_all_or_none(tmp_path, monkeypatch):
    """The second temporary fails (disk full): the first file keeps its old content and
    no temporary is left; without the failure both are written."""
    book, table = tmp_path / "s.xlsx", tmp_path / "s.csv"
    book.write_bytes(b"old book")

    def full_for_the_table(fd, data):
        if bytes(data) == b"new table":
            raise OSError(errno.ENOSPC, "No space left on device")
        return REAL_WRITE(fd, data)

    with monkeypatch.context() as m:
        m.setattr(os, "write", full_for_the_table)
        with pytest.raises(InputError) as e:
            write_all_atomically({book: b"new book", table: b"new table"}, force=True)
    assert str(e.value) == f"{table}: {FULL}"
    assert book.read_bytes() == b"old book" and not table.exists()
    assert os.listdir(tmp_path) == ["s.xlsx"]
    write_all_atomically({book: b"new book", table: b"new table"}, force=True)
    assert book.read_bytes() == b"new book" and table.read_bytes() == b"new table"
    assert sorted(os.listdir(tmp_path)) == ["s.csv", "s.xlsx"]


def test_every_temporary_is_complete_before_the_first_rename(tmp_path, monkeypatch):
    """Both temporaries exist, complete, when the first one is renamed."""
    seen = []

    def looking_replace(src, dst):
        seen.append(sorted(Path(p).read_bytes() for p in tmp_path.iterdir()
                           if p.name.endswith(TEMP_SUFFIX)))
        return REAL_REPLACE(src, dst)

    monkeypatch.setattr(os, "replace", looking_replace)
    write_all_atomically({tmp_path / "a.txt": b"aaa", tmp_path / "b.txt": b"bbb"})
    assert seen == [[b"aaa", b"bbb"], [b"bbb"]]


# ---------------------------------------------------------------------- building outputs
class Noisy:
    """A half-written stream whose close fails when it is collected."""

    def __del__(self):
        raise OSError(errno.EIO, "close failed")


def test_writing_to_names_the_output_and_releases_the_failed_streams(monkeypatch, capfd):
    """An OSError while an output is built becomes the message naming it; the stream
    the failed frame held is freed at once, its failing close prints nothing, and the
    hook for such errors is the one from before."""
    reported = []
    monkeypatch.setattr(sys, "unraisablehook", reported.append)
    refs = []

    def build():
        stream = Noisy()
        stream.cycle = stream  # only the garbage collector frees it
        refs.append(weakref.ref(stream))
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(InputError) as e:
        with writing_to(OUT):
            build()
    assert str(e.value) == f"{OUT}: {FULL}"
    assert refs[0]() is None
    assert sys.unraisablehook == reported.append
    assert reported == []
    assert capfd.readouterr().err == ""
    gc.collect()


@pytest.mark.parametrize("code, reason", [("IO_EFBIG", "the file " + EFBIG_TAIL),
                                          ("IO_ENOSPC", FULL)])
def test_lxml_serialisation_errors_become_the_os_message(code, reason):
    """lxml's SerialisationError('IO_E...') is the errno it names."""
    with pytest.raises(InputError) as e:
        with writing_to(str(OUT)):
            raise SerialisationError(code)
    assert str(e.value) == f"{OUT}: {reason}"
    assert e.value.source == str(OUT)


@pytest.mark.parametrize("exc", [SerialisationError("IO_EWHATEVER"),
                                 SerialisationError("unknown error"),
                                 ValueError("IO_EFBIG")])
def test_other_errors_while_building_pass_unchanged(exc):
    """An unknown IO code, a SerialisationError without one, or another exception is
    not an output error: it passes through as it was."""
    with pytest.raises(type(exc)) as e:
        with writing_to(OUT):
            raise exc
    assert e.value is exc


def _book(value="x"):
    wb = openpyxl.Workbook()
    wb.active["A1"] = value
    return wb


def test_workbook_bytes_are_the_saved_workbook():
    """The bytes read back as the workbook that was saved."""
    data = workbook_bytes(_book("hello"), OUT)
    assert openpyxl.load_workbook(io.BytesIO(data)).active["A1"].value == "hello"


def test_a_failing_workbook_save_names_the_output(monkeypatch):
    """A save that hits a full disk (openpyxl's own temporaries) names the output."""
    wb = _book()
    monkeypatch.setattr(wb, "save", raise_(OSError(errno.ENOSPC, "No space left")))
    with pytest.raises(InputError) as e:
        workbook_bytes(wb, OUT)
    assert str(e.value) == f"{OUT}: {FULL}"


def test_save_workbook_writes_refuses_and_replaces(tmp_path):
    """A new workbook is written; an existing one is kept without force and replaced
    with it."""
    out = tmp_path / "r.xlsx"
    save_workbook(_book("one"), out)
    assert openpyxl.load_workbook(out).active["A1"].value == "one"
    with pytest.raises(InputError) as e:
        save_workbook(_book("two"), out)
    assert str(e.value) == f"{out}: {EXISTS}"
    assert openpyxl.load_workbook(out).active["A1"].value == "one"
    save_workbook(_book("three"), out, force=True)
    assert openpyxl.load_workbook(out).active["A1"].value == "three"
    assert os.listdir(tmp_path) == ["r.xlsx"]


def test_save_workbook_refuses_an_input_before_building_it(tmp_path):
    """The output that is an input is refused before the workbook is saved to memory."""
    src = tmp_path / "in.xlsx"
    save_workbook(_book("input"), src)
    wb = _book("output")
    saves = []
    real_save = wb.save
    wb.save = lambda target: (saves.append(target), real_save(target))[1]
    with pytest.raises(InputError) as e:
        save_workbook(wb, src, force=True, inputs=[src])
    assert str(e.value) == (f"{src}: the output would overwrite the input file in.xlsx: "
                            "choose another output name")
    assert saves == []
    assert openpyxl.load_workbook(src).active["A1"].value == "input"


def test_save_workbook_names_the_output_when_building_fails(tmp_path, monkeypatch):
    """A full disk while the workbook is built gives the message naming the output,
    and nothing is written."""
    wb = _book()
    monkeypatch.setattr(wb, "save", raise_(OSError(errno.ENOSPC, "No space left")))
    out = tmp_path / "r.xlsx"
    with pytest.raises(InputError) as e:
        save_workbook(wb, out)
    assert str(e.value) == f"{out}: {FULL}"
    assert os.listdir(tmp_path) == []

