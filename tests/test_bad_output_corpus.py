"""The bad-output corpus: outputs that cannot be written, processes that die or are
stopped, and what coordfit says then.

Like the bad-input corpus (whose helpers this reuses), every case hashes its inputs
before and after, runs under a time limit, and checks the exact message, that no
traceback or "internal error" is printed, and which files exist afterwards.
"""
import os
import resource
import subprocess
import sys

import pytest
from test_bad_input_corpus import PAIR, TIME_LIMIT, digest, run_case

from helpers import EXAMPLES, ROOT

LONG = "a" * 300  # one path component over the 255 characters file systems allow
EXAMPLE_PAIR = [str(EXAMPLES / "seed1_measured.csv"), str(EXAMPLES / "seed1_reference.csv")]


def run_process(tmp_path, files: dict, args: list, *, inputs=None, **popen):
    """``coordfit args`` in its own process (for what a test runner cannot fake: the
    standard output, resource limits, signals); returns (code, stdout, stderr)."""
    for name, content in files.items():
        (tmp_path / name).write_text(content, encoding="utf-8")
    watched = [tmp_path / n for n in (inputs if inputs is not None else files)]
    before = {p: digest(p) for p in watched}
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("COORDFIT_DEBUG", None)
    popen.setdefault("stdout", subprocess.PIPE)
    done = subprocess.run([sys.executable, "-m", "excel_addin.cli",
                           *(a.format(d=tmp_path) for a in args)], cwd=tmp_path, env=env,
                          stderr=subprocess.PIPE, text=True, timeout=TIME_LIMIT, **popen)
    assert "Traceback" not in done.stderr and "internal error" not in done.stderr, done.stderr
    assert "Exception ignored" not in done.stderr, done.stderr
    assert {p: digest(p) for p in watched} == before, "an input file was changed"
    return done.returncode, done.stdout, done.stderr


def one_error(err: str) -> str:
    """The one line coordfit prints for a refused output, without its prefix."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("coordfit: error: "), err
    return lines[0][len("coordfit: error: "):]


# ---------------------------------------------------------------------- the standard output
def test_standard_output_on_a_full_device(tmp_path):
    with open("/dev/full", "w") as full:
        code, _, err = run_process(tmp_path, PAIR, ["fit", "{d}/m.csv", "{d}/r.csv"],
                                   stdout=full)
    assert code == 2
    assert one_error(err) == ("standard output: cannot write (No space left on device); what "
                              "was printed is incomplete")


def test_standard_output_closed(tmp_path):
    code, _, err = run_process(tmp_path, PAIR, ["fit", "{d}/m.csv", "{d}/r.csv"],
                               stdout=subprocess.DEVNULL,
                               preexec_fn=lambda: os.close(1))
    assert code == 2
    assert one_error(err) == ("the standard output is closed: give the command somewhere to "
                              "write, e.g. > out.txt or > /dev/null")


# ---------------------------------------------------------------------- output paths
@pytest.mark.parametrize("case_id, args, where, message", [
    ("long-name-template", ["template", "{d}/" + LONG + ".xlsx"], "{d}/" + LONG + ".xlsx",
     "a name in this path is longer than the file system allows (255 characters): choose a "
     "shorter name"),
    ("long-name-report", ["report", "{d}/m.csv", "{d}/r.csv", "-o", "{d}/" + LONG + ".xlsx"],
     "{d}/" + LONG + ".xlsx",
     "a name in this path is longer than the file system allows (255 characters): choose a "
     "shorter name"),
    ("long-name-batch-folder", ["batch", "{d}/m.csv,{d}/r.csv", "-o", "{d}/" + LONG + "/out"],
     "{d}/" + LONG + "/out/summary.xlsx",
     "a name in this path is longer than the file system allows (255 characters): choose a "
     "shorter name"),
    ("batch-folder-under-a-file", ["batch", "{d}/m.csv,{d}/r.csv", "-o", "{d}/m.csv/out"],
     "{d}/m.csv/out/summary.xlsx",
     "a part of this path is a file, not a folder: choose another output name"),
    ("demo-folder-under-a-file", ["demo", "--outdir", "{d}/m.csv/out"], "{d}/m.csv/out",
     "a part of this path is a file, not a folder: choose another output folder"),
    ("lite-folder-under-a-file", ["lite", "--wheel", "https://example.com/coordfit-0.1.0-py3-"
                                  "none-any.whl", "--outdir", "{d}/m.csv/lite"],
     "{d}/m.csv/lite", "a part of this path is a file, not a folder: choose another output "
     "folder"),
    ("demo-in-proc", ["demo", "--outdir", "/proc/coordfit-demo"], "/proc/coordfit-demo",
     "this folder cannot be made here (the place does not take new folders): choose another "
     "output folder"),
    ("batch-in-proc", ["batch", "{d}/m.csv,{d}/r.csv", "-o", "/proc/coordfit-batch"],
     "/proc/coordfit-batch", "this folder cannot be made here (the place does not take new "
     "folders): choose another output folder"),
    ("report-in-proc", ["report", "{d}/m.csv", "{d}/r.csv", "-o", "/proc/self/r.xlsx"],
     "/proc/self/r.xlsx", "the folder /proc/self does not take new files: choose another "
     "folder"),
])
def test_output_path_that_cannot_be_written(tmp_path, case_id, args, where, message):
    code, _, err = run_case(tmp_path, PAIR, args)
    assert code == 2, err
    assert one_error(err) == f"{where.format(d=tmp_path)}: {message}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "r.csv"]


@pytest.fixture
def read_only_folder(tmp_path):
    """A folder on a read-only file system (a tmpfs mounted ro); root alone ignores a
    folder's permission bits, so this is how a read-only place is made for any user."""
    folder = tmp_path / "ro"
    folder.mkdir()
    try:
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs",
                                  str(folder)], capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        mounted = None
    if mounted is None or mounted.returncode != 0:
        pytest.skip("cannot mount a read-only file system here (needs root)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], capture_output=True, timeout=10)


@pytest.mark.parametrize("args, where, message", [
    (["demo", "--outdir", "{ro}"], "{ro}/example.xlsx",
     "this place is read-only: cannot write the file here; choose a folder you can write to"),
    (["demo", "--outdir", "{ro}/out"], "{ro}/out",
     "this place is read-only: cannot write the folder here; choose a folder you can write to"),
    (["lite", "--wheel", "https://example.com/coordfit-0.1.0-py3-none-any.whl", "--outdir",
      "{ro}"], "{ro}/main.py",
     "this place is read-only: cannot write the file here; choose a folder you can write to"),
])
def test_read_only_place(tmp_path, read_only_folder, args, where, message):
    ro = str(read_only_folder)
    code, _, err = run_case(tmp_path, {}, [a.replace("{ro}", ro) for a in args])
    assert code == 2, err
    assert one_error(err) == f"{where.format(ro=ro)}: {message.format(ro=ro)}"
    assert list(read_only_folder.iterdir()) == []


def _file_size_limit():
    resource.setrlimit(resource.RLIMIT_FSIZE, (10 * 1024, 10 * 1024))


@pytest.mark.parametrize("args, output", [
    (["template", "{d}/big.xlsx", "--example"], "big.xlsx"),
    (["report", "{d}/m.csv", "{d}/r.csv", "-o", "{d}/r.xlsx"], "r.xlsx"),
])
def test_file_size_limit(tmp_path, args, output):
    code, _, err = run_process(tmp_path, PAIR, args, preexec_fn=_file_size_limit)
    assert code == 2
    assert one_error(err) == (f"{tmp_path / output}: the file would pass the file size limit "
                              "of this system or process (ulimit -f): raise the limit or "
                              "choose another place; nothing was written")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "r.csv"]
