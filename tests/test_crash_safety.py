"""A report write killed at any moment leaves the old report or the complete new one;
a closed pipe ends the command quietly; template drop-downs refuse wrong entries."""
import os
import signal
import subprocess
import sys
import textwrap
import time
import zipfile

import pytest

from coordfit.excel_addin.files.template import build_template

from helpers import ROOT

WRITER = textwrap.dedent("""
    import sys
    import numpy as np
    from coordfit import engine
    from coordfit.excel_addin.files.report import write_report
    from coordfit.excel_addin.settings import defaults
    from coordfit.excel_addin.books import InputBook

    rng = np.random.default_rng(1)
    n = 1500
    src = engine.PointSet.from_array(rng.uniform(0, 1000, (n, 3)))
    dst = engine.PointSet.from_array(src.coords + rng.normal(0, 0.001, (n, 3)) + 5,
                                     names=src.names)
    book = InputBook(measured=src, reference=dst, measured_all=src, reference_all=dst,
                     settings=defaults(), path=None, raw={})
    result = engine.fit(src, dst)
    print("ready", flush=True)
    write_report(book, result, sys.argv[1], force=True, input_name="big")
    print("done", flush=True)
""")


def _own_temporary(folder, pid):
    """The writer's temporary file (named with its process id), once it exists."""
    return [p for p in folder.iterdir() if p.name.endswith(".coordfit-tmp")
            and f".{pid}." in p.name]


def _outcome(target):
    data = target.read_bytes()
    if data == b"the old report":
        return "old"
    with zipfile.ZipFile(target) as zf:
        assert zf.testzip() is None  # complete: every member reads back
    target.write_bytes(b"the old report")
    return "new"


@pytest.mark.slow
def test_kill_during_report_write_keeps_old_or_complete_new(tmp_path):
    """Killed the moment its temporary file appears (the report is being written), the
    writer leaves the old report, or, had the rename already happened, the complete new
    one; a writer left alone leaves the complete new report and clears the temporaries
    of the killed ones."""
    target = tmp_path / "big_report.xlsx"
    target.write_bytes(b"the old report")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    outcomes = []
    for kill in (True, True, False):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(target)], cwd=ROOT, env=env,
                                stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 60
        while kill and proc.poll() is None and time.monotonic() < deadline:
            if _own_temporary(tmp_path, proc.pid):
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.0005)
        proc.wait(timeout=120)
        outcomes.append((proc.returncode, _outcome(target)))
    assert outcomes[-1] == (0, "new")
    assert (-signal.SIGKILL, "old") in outcomes[:2]  # a kill landed during the write
    assert [p.name for p in tmp_path.iterdir()] == [target.name]


def test_closed_pipe_exits_quietly(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    m, r = ROOT / "examples" / "seed1_measured.csv", ROOT / "examples" / "seed1_reference.csv"
    many = tmp_path / "many.csv"  # far more output than a pipe buffers
    many.write_text("".join(f"p{k},{k},{k % 7},{k % 11}\n" for k in range(50000)))
    script = (f"{sys.executable} -m coordfit fit {m} {r} --apply {many} | head -1; "
              "echo status ${PIPESTATUS[0]}")
    proc = subprocess.run(["bash", "-c", script], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.stdout.splitlines()[-1] == "status 141"
    assert proc.stderr == ""


def test_template_drop_downs_stop_wrong_entries():
    wb = build_template()
    for ws in (wb["Settings"], wb["Measured"]):
        validations = ws.data_validations.dataValidation
        assert validations
        for dv in validations:
            assert dv.showErrorMessage and dv.errorStyle == "stop" and dv.error
    model = next(dv for dv in wb["Settings"].data_validations.dataValidation
                 if str(dv.sqref) == "B2")
    assert model.error == ("model: choose one of rigid, similarity, affine, translation, "
                           "helmert2d, site")
