"""The bad-output corpus: outputs that cannot be written, processes that die or are
stopped, and what coordfit says then.

Like the bad-input corpus (whose helpers this reuses), every case hashes its inputs
before and after, runs under a time limit, and checks the exact message, that no
traceback or "internal error" is printed, and which files exist afterwards.
"""
import csv
import errno
import io
import os
import resource
import signal
import stat
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from openpyxl import load_workbook
from test_bad_input_corpus import PAIR, TIME_LIMIT, digest, run_case, template

from coordfit.excel_addin.files import safe_write
from coordfit.excel_addin.files.safe_write import save_workbook

from helpers import EXAMPLES, ROOT, edited_package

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
    done = subprocess.run([sys.executable, "-m", "coordfit",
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


# ---------------------------------------------------------------------- what --force replaces
def test_force_never_replaces_a_device_or_a_fifo(tmp_path):
    os.mkfifo(tmp_path / "pipe.xlsx")
    for target in (tmp_path / "pipe.xlsx", Path("/dev/null")):
        code, _, err = run_case(tmp_path, PAIR, ["report", "{d}/m.csv", "{d}/r.csv", "-o",
                                                 str(target), "--force"])
        assert code == 2, err
        assert one_error(err) == (f"{target}: this is not a regular file (a device, a FIFO "
                                  "or a socket): coordfit writes only regular files; choose "
                                  "another output name")
    assert stat.S_ISFIFO((tmp_path / "pipe.xlsx").lstat().st_mode)
    assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)


def test_force_writes_through_a_link_and_keeps_it(tmp_path):
    real = tmp_path / "real" / "job.xlsx"
    real.parent.mkdir()
    real.write_bytes(b"an old workbook")
    (tmp_path / "link.xlsx").symlink_to(real)
    code, _, err = run_case(tmp_path, PAIR, ["template", "{d}/link.xlsx", "--measured",
                                             "{d}/m.csv", "--force"])
    assert code == 0, err
    assert (tmp_path / "link.xlsx").is_symlink()
    assert os.readlink(tmp_path / "link.xlsx") == str(real)
    assert load_workbook(real)["Measured"]["A2"].value == "m1"
    assert sorted(p.name for p in real.parent.iterdir()) == ["job.xlsx"]  # no temporaries


def test_a_link_to_an_input_is_refused(tmp_path):
    (tmp_path / "link.csv").symlink_to(tmp_path / "m.csv")
    code, _, err = run_case(tmp_path, PAIR, ["fit", "{d}/m.csv", "{d}/r.csv", "--apply",
                                             "{d}/r.csv", "--out", "{d}/link.csv", "--force"])
    assert code == 2
    assert one_error(err) == (f"{tmp_path / 'link.csv'}: the output would overwrite the input "
                              "file m.csv: choose another output name")
    assert (tmp_path / "link.csv").is_symlink()


# ---------------------------------------------------------------------- import --in-place
def test_import_in_place_through_a_link_replaces_the_workbook(tmp_path):
    save_workbook(template(), tmp_path / "real.xlsx")
    (tmp_path / "job.xlsx").symlink_to(tmp_path / "real.xlsx")
    code, out, err = run_case(tmp_path, {"new.csv": "a,1,2,3\nb,4,5,6\nc,7,8,10\n"},
                              ["import", "{d}/job.xlsx", "--reference", "{d}/new.csv",
                               "--in-place"])
    assert code == 0, err
    assert (tmp_path / "job.xlsx").is_symlink()
    ws = load_workbook(tmp_path / "real.xlsx")["Reference"]
    assert [ws[f"A{r}"].value for r in (2, 3, 4)] == ["a", "b", "c"]


def macro_workbook() -> bytes:
    """The template as a macro-enabled workbook, with the VBA project of xlwings' own
    quickstart workbook (real macros) in its package."""
    import xlwings

    with zipfile.ZipFile(Path(xlwings.__file__).parent / "quickstart.xlsm") as zf:
        vba = zf.read("xl/vbaProject.bin")

    def edit(name, data):
        if name == "[Content_Types].xml":
            return data.replace(
                b"application/vnd.openxmlformats-officedocument.spreadsheetml.sheet.main+xml",
                MACRO_BOOK.encode()).replace(b"<Default ", (
                    f'<Default Extension="bin" ContentType="{VBA_PART}"/><Default ').encode(), 1)
        if name == "xl/_rels/workbook.xml.rels":
            return data.replace(b"</Relationships>", (
                f'<Relationship Id="rIdVBA" Type="{VBA_RELATION}" Target="vbaProject.bin"/>'
                "</Relationships>").encode())
        return data
    book = io.BytesIO(edited_package(template(), edit))
    with zipfile.ZipFile(book, "a", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("xl/vbaProject.bin", vba)
    return book.getvalue()


MACRO_BOOK = "application/vnd.ms-excel.sheet.macroEnabled.main+xml"
VBA_PART = "application/vnd.ms-office.vbaProject"
VBA_RELATION = "http://schemas.microsoft.com/office/2006/relationships/vbaProject"


def test_import_in_place_keeps_the_macros(tmp_path):
    book = macro_workbook()
    (tmp_path / "job.xlsm").write_bytes(book)
    with zipfile.ZipFile(io.BytesIO(book)) as zf:
        vba = zf.read("xl/vbaProject.bin")
    code, _, err = run_case(tmp_path, {"new.csv": "a,1,2,3\nb,4,5,6\nc,7,8,10\n"},
                            ["import", "{d}/job.xlsm", "--reference", "{d}/new.csv",
                             "--in-place"])
    assert code == 0, err
    with zipfile.ZipFile(tmp_path / "job.xlsm") as zf:
        assert zf.read("xl/vbaProject.bin") == vba
        assert MACRO_BOOK in zf.read("[Content_Types].xml").decode()
        assert "vbaProject.bin" in zf.read("xl/_rels/workbook.xml.rels").decode()
    ws = load_workbook(tmp_path / "job.xlsm", keep_vba=True)["Reference"]
    assert [ws[f"A{r}"].value for r in (2, 3, 4)] == ["a", "b", "c"]


def test_import_of_a_macro_workbook_to_xlsx_is_refused(tmp_path):
    (tmp_path / "job.xlsm").write_bytes(macro_workbook())
    code, _, err = run_case(tmp_path, {"new.csv": "a,1,2,3\nb,4,5,6\nc,7,8,10\n"},
                            ["import", "{d}/job.xlsm", "--reference", "{d}/new.csv", "-o",
                             "{d}/out.xlsx"], inputs=["job.xlsm", "new.csv"])
    assert code == 2
    assert one_error(err) == (f"{tmp_path / 'out.xlsx'}: job.xlsm holds macros, which a .xlsx "
                              "file cannot keep: give the output the suffix .xlsm")
    assert not (tmp_path / "out.xlsx").exists()


# ---------------------------------------------------------------------- demo
def test_demo_replaces_only_its_own_outputs(tmp_path):
    out = tmp_path / "out"
    code, _, err = run_case(tmp_path, {}, ["demo", "--outdir", "{d}/out"])
    assert code == 0, err
    first = [(out / n).stat().st_ino for n in ("example.xlsx", "example_report.xlsx")]
    code, _, err = run_case(tmp_path, {}, ["demo", "--outdir", "{d}/out"])
    assert code == 0, err  # its own earlier outputs: replaced (a new file each, renamed)
    assert [(out / n).stat().st_ino for n in ("example.xlsx", "example_report.xlsx")] != first
    save_workbook(template(), out / "example.xlsx", force=True)  # now the user's own
    code, _, err = run_case(tmp_path, {}, ["demo", "--outdir", "{d}/out"],
                            inputs=["out/example.xlsx"])
    assert code == 2
    assert one_error(err) == (f"{out / 'example.xlsx'}: the file exists and was not written "
                              "by 'coordfit demo': move it away, choose another --outdir, or "
                              "add --force")
    code, _, err = run_case(tmp_path, {}, ["demo", "--outdir", "{d}/out", "--force"])
    assert code == 0, err


def test_demo_keeps_a_users_file_with_a_reports_name(tmp_path):
    (tmp_path / "out").mkdir()
    code, _, err = run_case(tmp_path, {"out/example_report.xlsx": "my notes"},
                            ["demo", "--outdir", "{d}/out"])
    assert code == 2
    assert "example_report.xlsx: the file exists and was not written by 'coordfit demo'" in err
    assert not (tmp_path / "out" / "example.xlsx").exists()


def test_demo_keeps_another_jobs_report_at_its_reports_path(tmp_path):
    """Every coordfit report carries the report title; demo's own carry theirs, so a
    report of another job named example_report.xlsx is not demo's to replace."""
    (tmp_path / "out").mkdir()
    code, _, err = run_case(tmp_path, PAIR, ["report", "{d}/m.csv", "{d}/r.csv", "-o",
                                             "{d}/out/example_report.xlsx"])
    assert code == 0, err
    theirs = tmp_path / "out" / "example_report.xlsx"
    code, _, err = run_case(tmp_path, {}, ["demo", "--outdir", "{d}/out"],
                            inputs=["out/example_report.xlsx"])
    assert code == 2
    assert one_error(err) == (f"{theirs}: the file exists and was not written by 'coordfit "
                              "demo': move it away, choose another --outdir, or add --force")
    assert not (tmp_path / "out" / "example.xlsx").exists()
    code, _, err = run_case(tmp_path, {}, ["demo", "--outdir", "{d}/out", "--force"])
    assert code == 0, err
    assert load_workbook(theirs).properties.title == "coordfit example report"
    code, _, err = run_case(tmp_path, {}, ["demo", "--outdir", "{d}/out"])
    assert code == 0, err  # now demo's own: replaced without --force


# ---------------------------------------------------------------------- batch faults
def test_batch_full_disk_at_the_summary_writes_neither_and_lists_the_failures(tmp_path,
                                                                             monkeypatch):
    real_open, real_write = os.open, os.write
    summary_fds = set()

    def tracking_open(path, flags, mode=0o777, **kw):
        fd = real_open(path, flags, mode, **kw)
        if ".summary.csv." in str(path):
            summary_fds.add(fd)
        return fd

    def full(fd, data):
        if fd in summary_fds:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(fd, data)

    monkeypatch.setattr(safe_write.os, "open", tracking_open)
    monkeypatch.setattr(safe_write.os, "write", full)
    files = {**PAIR, "bad.csv": "a,1,2\n"}
    code, _, err = run_case(tmp_path, files, ["batch", "{d}/m.csv,{d}/r.csv",
                                              "{d}/bad.csv,{d}/r.csv", "-o", "{d}/out",
                                              "--jobs", "1"])
    assert code == 2
    lines = err.splitlines()
    assert lines[0].startswith(f"  {tmp_path / 'bad.csv'},{tmp_path / 'r.csv'}: ")
    assert lines[1:] == [
        f"coordfit: error: {tmp_path / 'out' / 'summary.csv'}: the disk is full: free some "
        "space (or choose another folder) and run again; summary.xlsx and summary.csv were not "
        "written, the reports of 1 of 2 inputs were"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["m_report.xlsx"]


def test_batch_worker_that_dies_fails_its_input_alone(tmp_path, monkeypatch):
    import coordfit.excel_addin.batch as batch

    real = batch.make_report

    def dies(path, *args, **kwargs):
        if Path(path).name == "two.xlsx":
            os.kill(os.getpid(), signal.SIGKILL)  # the worker process, as kill -9 does
        return real(path, *args, **kwargs)

    monkeypatch.setattr(batch, "make_report", dies)
    code, _, err = run_case(tmp_path, {n: template() for n in ("one.xlsx", "two.xlsx",
                                                                "three.xlsx", "four.xlsx")},
                            ["batch", "{d}/one.xlsx", "{d}/two.xlsx", "{d}/three.xlsx",
                             "{d}/four.xlsx", "-o", "{d}/out", "--jobs", "2"])
    assert code == 101, err
    rows = [r for r in load_workbook(tmp_path / "out" / "summary.xlsx").active.iter_rows(
        min_row=2, values_only=True)]
    assert [(Path(r[0]).name, r[1]) for r in rows] == [
        ("one.xlsx", "ok"), ("two.xlsx", "error"), ("three.xlsx", "ok"), ("four.xlsx", "ok")]
    assert rows[1][9] == ("the process working on this input ended unexpectedly (killed by "
                          "SIGKILL); no report is listed for it: run it again, and report it "
                          "with this input if it happens again")
    assert sorted(p.name for p in (tmp_path / "out").glob("*_report.xlsx")) == [
        "four_report.xlsx", "one_report.xlsx", "three_report.xlsx"]
    assert f"  {tmp_path / 'two.xlsx'}: the process working on this input ended" in err


def big_pair(tmp_path, k: int, n: int = 1500) -> str:
    """A pair of point files large enough that its report takes a noticeable time."""
    rng = np.random.default_rng(k)
    xyz = rng.uniform(0, 1000, (n, 3))
    moved = xyz + 5 + rng.normal(0, 0.001, (n, 3))
    for name, coords in ((f"m{k}.csv", xyz), (f"r{k}.csv", moved)):
        (tmp_path / name).write_text("".join(f"p{i},{x:.4f},{y:.4f},{z:.4f}\n"
                                             for i, (x, y, z) in enumerate(coords)))
    return f"{tmp_path / f'm{k}.csv'},{tmp_path / f'r{k}.csv'}"


def children(pid: int) -> list:
    """The child processes of ``pid``, started by any of its threads."""
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return found


def gone(pid: int) -> bool:
    """The process has ended (a zombie no one reaps counts as ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in "ZX"
    except OSError:
        return True


def descendants(pid: int) -> list:
    found = children(pid)
    for child in list(found):
        found += descendants(child)
    return found


def start_batch(tmp_path, pairs: int, *extra):
    items = [big_pair(tmp_path, k) for k in range(pairs)]
    inputs = sorted(tmp_path.glob("*.csv"))
    before = {p: digest(p) for p in inputs}
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "coordfit", "batch", *items, "-o",
                             str(tmp_path / "out"), "--jobs", "2", *extra], cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, inputs, before


def wait_until(condition, seconds: float = TIME_LIMIT) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def _has_dask():
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("executor, sig", [
    ("local", signal.SIGTERM), ("local", signal.SIGINT),
    pytest.param("dask", signal.SIGTERM, marks=pytest.mark.skipif(
        not _has_dask(), reason="dask.distributed is not installed"))])
@pytest.mark.slow
def test_batch_stopped_by_a_signal_stops_its_workers_and_writes_the_summary(tmp_path,
                                                                          executor, sig):
    proc, inputs, before = start_batch(tmp_path, 8, "--executor", executor)
    try:
        # a LocalCluster takes a few seconds to start on a busy machine
        wait_until(lambda: any((tmp_path / "out").glob("*_report.xlsx")),
                   TIME_LIMIT * (3 if executor == "dask" else 1))
        workers = descendants(proc.pid)
        assert len(workers) >= 2
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=TIME_LIMIT)
    finally:
        proc.kill()
    assert proc.returncode == 128 + sig
    assert "Traceback" not in err and "internal error" not in err, err
    wait_until(lambda: all(gone(w) for w in workers), 5)
    rows = list(csv.DictReader((tmp_path / "out" / "summary.csv").read_text().splitlines()))
    status = [r["status"] for r in rows]
    assert len(rows) == 8 and "stopped" in status
    assert any(r["report"] for r in rows)  # the stop came after the first report
    assert set(status) <= {"ok", "stopped"}
    assert {r["message"] for r in rows if r["status"] == "stopped"} <= {
        f"not done: the batch was stopped by {sig.name}",
        f"stopped by {sig.name} just after its report was written: the report is complete, "
        "its figures are not in this summary"}
    done = status.count("ok")
    assert err.strip().splitlines()[-1] == (
        f"coordfit: stopped by {sig.name}: {done} of 8 inputs done; summary: "
        f"{tmp_path / 'out' / 'summary.xlsx'}, {tmp_path / 'out' / 'summary.csv'}")
    reports = sorted(p.name for p in (tmp_path / "out").iterdir() if p.name.endswith(".xlsx")
                     and p.name != "summary.xlsx")
    assert reports == sorted(Path(r["report"]).name for r in rows if r["report"])
    assert all(r["report"] for r in rows if r["status"] == "ok")
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]
    assert {p: digest(p) for p in inputs} == before


@pytest.mark.slow
def test_batch_worker_killed_from_outside_fails_one_input(tmp_path):
    proc, inputs, before = start_batch(tmp_path, 6)
    try:
        wait_until(lambda: len(children(proc.pid)) == 2)
        os.kill(children(proc.pid)[0], signal.SIGKILL)
        _, err = proc.communicate(timeout=3 * TIME_LIMIT)
    finally:
        proc.kill()
    assert proc.returncode == 101, err
    assert "Traceback" not in err and "internal error" not in err, err
    rows = list(csv.DictReader((tmp_path / "out" / "summary.csv").read_text().splitlines()))
    assert sorted(r["status"] for r in rows) == ["error"] + ["ok"] * 5
    (dead,) = [r for r in rows if r["status"] == "error"]
    assert "ended unexpectedly (killed by SIGKILL)" in dead["message"]
    assert {p: digest(p) for p in inputs} == before


# ---------------------------------------------------------------------- messages
def test_batch_shows_no_progress_bar_unless_on_a_terminal(tmp_path):
    import fcntl
    import pty
    import struct
    import termios

    args = ["batch", "{d}/m.csv,{d}/r.csv", "-o", "{d}/out"]
    code, out, err = run_process(tmp_path, PAIR, args)
    assert code == 0, err
    assert err == ""
    assert out.splitlines()[0] == (f"1 of 1 inputs done; summary: {tmp_path / 'out'}/summary"
                                   f".xlsx, {tmp_path / 'out'}/summary.csv")
    main_end, terminal = pty.openpty()
    fcntl.ioctl(terminal, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    try:
        code, _, _ = run_process(tmp_path, {}, args + ["--force"], inputs=["m.csv", "r.csv"],
                                 stdin=subprocess.DEVNULL, pass_fds=(terminal,),
                                 preexec_fn=lambda: os.dup2(terminal, 2))
        shown = os.read(main_end, 65536).decode()
    finally:
        os.close(main_end)
        os.close(terminal)
    assert code == 0
    assert "coordfit batch: 100%" in shown  # a terminal does get the bar


def library_warnings_then_an_error(tmp_path) -> str:
    """coordfit fit, whose job first makes numpy and openpyxl warn, then fails."""
    return ("import sys, warnings\n"
            "import numpy as np\n"
            "from coordfit.engine.errors import InputError\n"
            "from coordfit.excel_addin.frontends import cli\n"
            "def job(*args, **kwargs):\n"
            "    np.float64(1.0) / np.float64(0.0)\n"
            "    warnings.warn('Unknown extension is not supported and will be removed')\n"
            "    raise InputError('the job failed', source='m.csv')\n"
            "cli.run_job = job\n"
            f"sys.argv = ['coordfit', 'fit', {str(tmp_path / 'm.csv')!r}, "
            f"{str(tmp_path / 'r.csv')!r}]\n"
            "cli.main()\n")


@pytest.mark.parametrize("debug", [False, True])
def test_library_warnings_only_with_coordfit_debug(tmp_path, debug):
    for name, text in PAIR.items():
        (tmp_path / name).write_text(text)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("COORDFIT_DEBUG", None)
    if debug:
        env["COORDFIT_DEBUG"] = "1"
    done = subprocess.run([sys.executable, "-c", library_warnings_then_an_error(tmp_path)],
                          env=env, capture_output=True, text=True, timeout=TIME_LIMIT)
    assert done.returncode == 2
    if debug:
        assert "RuntimeWarning: divide by zero" in done.stderr
        assert "UserWarning: Unknown extension" in done.stderr
    else:
        assert done.stderr == "coordfit: error: m.csv: the job failed\n"


@pytest.mark.parametrize("args, path", [
    (["fit", "{d}/folder", "{d}/r.csv"], "{d}/folder"),
    (["fit", "{d}/m.csv", "{d}/folder"], "{d}/folder"),
    (["fit", "{d}/m.csv", "{d}/r.csv", "--apply", "{d}/folder"], "{d}/folder"),
    (["apply", "{d}/m.csv", "--params", "{d}/folder"], "{d}/folder"),
    (["report", "{d}/folder"], "{d}/folder"),
    (["template", "{d}/t.xlsx", "--measured", "{d}/folder"], "{d}/folder"),
    (["import", "{d}/folder", "--measured", "{d}/m.csv"], "{d}/folder"),
])
def test_a_folder_as_input_gets_one_line(tmp_path, args, path):
    (tmp_path / "folder").mkdir()
    code, out, err = run_case(tmp_path, PAIR, args)
    assert code == 2
    assert err == (f"coordfit: error: {path.format(d=tmp_path)}: this is a folder, not a file: "
                   "give the path of a file\n")
    assert "Usage:" not in err + out


def test_an_unreadable_input_gets_one_line(tmp_path, monkeypatch):
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if str(p).endswith("m.csv")
                        else real_access(p, mode, **kw))
    code, out, err = run_case(tmp_path, PAIR, ["fit", "{d}/m.csv", "{d}/r.csv"])
    assert code == 2
    assert err == (f"coordfit: error: {tmp_path / 'm.csv'}: the file cannot be read (permission "
                   "denied): check its permissions\n")


def test_an_output_folder_that_is_a_file_gets_one_line(tmp_path):
    code, _, err = run_case(tmp_path, PAIR, ["demo", "--outdir", "{d}/m.csv"])
    assert code == 2
    assert err == (f"coordfit: error: {tmp_path / 'm.csv'}: a part of this path is a file, not "
                   "a folder: choose another output folder\n")


def test_a_long_job_header_is_cut_to_excels_limit(tmp_path):
    project = "Bridge & tunnel survey " + "x" * 300
    code, _, err = run_case(tmp_path, PAIR, ["report", "{d}/m.csv", "{d}/r.csv", "-o",
                                             "{d}/r.xlsx", "--project", project])
    assert code == 0, err
    with zipfile.ZipFile(tmp_path / "r.xlsx") as zf:
        sheets = [n for n in zf.namelist() if n.startswith("xl/worksheets/sheet")]
        headers = [_odd_header(zf.read(n)) for n in sheets]
    assert headers and all(h is not None for h in headers)
    for header in headers:
        assert len(header) == 255
        assert header.startswith("&LBridge && tunnel survey xxx")
        left = header[2:header.index("&C")]
        assert left.endswith("x\u2026")
        assert header.endswith(f"&Cm.csv, r.csv&Rreport {time.strftime('%Y-%m-%d')}")


def _odd_header(xml: bytes):
    from openpyxl.xml.functions import fromstring

    node = fromstring(xml).find(
        "{http://schemas.openxmlformats.org/spreadsheetml/2006/main}headerFooter/"
        "{http://schemas.openxmlformats.org/spreadsheetml/2006/main}oddHeader")
    return None if node is None else node.text
