"""``coordfit batch --executor dask``: the same summary, order, exit code and failure rows
as the local run, on a LocalCluster started by coordfit or on a running scheduler."""
import csv
import os
import signal
from pathlib import Path

import pytest
from click.testing import CliRunner
from test_bad_input_corpus import M_TEXT, R_TEXT, digest, setting, template, time_limit

from coordfit.excel_addin.files.safe_write import save_workbook
from coordfit.excel_addin.frontends.cli import main

# a cluster of processes each: run by `make test-slow` (and CI)
pytestmark = pytest.mark.slow

distributed = pytest.importorskip("distributed")

DASK_SECONDS = 120  # a LocalCluster's start and stop included, on a busy machine


@pytest.fixture
def inputs(tmp_path):
    """Workbooks with and without a tolerance, a point-file pair, and a bad input."""
    save_workbook(template(edit=setting("tolerance", 1.0)), tmp_path / "pass.xlsx")
    save_workbook(template(edit=setting("tolerance", 0.1)), tmp_path / "fail.xlsx")
    save_workbook(template(), tmp_path / "plain.xlsx")
    (tmp_path / "m.csv").write_text(M_TEXT)
    (tmp_path / "r.csv").write_text(R_TEXT)
    (tmp_path / "bad.csv").write_text("a,1,2\n")
    pairs = [f"{tmp_path / m},{tmp_path / 'r.csv'}" for m in ("m.csv", "bad.csv")]
    items = [str(tmp_path / n) for n in ("pass.xlsx", "fail.xlsx", "plain.xlsx")] + pairs
    return tmp_path, items


def run_batch_cli(items, outdir, *extra, seconds=DASK_SECONDS):
    with time_limit(seconds):
        result = CliRunner().invoke(main, ["batch", *items, "-o", str(outdir), "--tolerance",
                                           "0.5", *extra])
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr
    return result


def summary(outdir: Path) -> list:
    """The summary rows, with the report's folder left out (each run has its own)."""
    with open(outdir / "summary.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        row["report"] = Path(row["report"]).name if row["report"] else ""
    return rows


def test_dask_batch_on_a_local_cluster_equals_the_serial_run(inputs):
    folder, items = inputs
    before = {p: digest(p) for p in folder.iterdir()}
    serial = run_batch_cli(items, folder / "serial", "--jobs", "1")
    dask = run_batch_cli(items, folder / "dask", "--executor", "dask", "--jobs", "2")
    assert serial.exit_code == dask.exit_code == 101
    assert dask.stdout.replace("/dask/", "/serial/") == serial.stdout
    assert dask.stderr == serial.stderr
    rows = summary(folder / "dask")
    assert rows == summary(folder / "serial")
    assert [r["status"] for r in rows] == ["ok", "ok", "ok", "ok", "error"]
    # plain.xlsx sets no tolerance: it passes on the statistical tests alone
    assert [r["verdict"] for r in rows] == ["PASS", "FAIL", "PASS", "PASS", ""]
    assert rows[1]["reason"].startswith("tolerance: ")
    assert sorted(p.name for p in (folder / "dask").glob("*_report.xlsx")) == [
        "fail_report.xlsx", "m_report.xlsx", "pass_report.xlsx", "plain_report.xlsx"]
    assert {p: digest(p) for p in before} == before


@pytest.fixture
def cluster(tmp_path):
    """A running cluster of two single-threaded workers, as a user's would be."""
    from coordfit.excel_addin.dask_batch import start_local_cluster

    with time_limit(DASK_SECONDS):
        local = start_local_cluster(2, str(tmp_path / "scratch"))
    try:
        yield local
    finally:
        local.close()


def _dies_on_fail(job):
    """A task whose worker process dies on the input fail.xlsx (as a kill -9 would)."""
    from coordfit.excel_addin.batch import run_job_row
    from coordfit.excel_addin.settings import defaults

    if Path(job.first).name == "fail.xlsx":
        os.kill(os.getpid(), signal.SIGKILL)
    return run_job_row(job, settings=defaults(), force=False)


def test_dask_batch_on_a_running_scheduler(inputs, cluster):
    folder, items = inputs
    serial = run_batch_cli(items, folder / "serial", "--jobs", "1")
    dask = run_batch_cli(items, folder / "dask", "--executor", "dask", "--scheduler",
                         cluster.scheduler_address)
    assert dask.exit_code == serial.exit_code == 101
    assert summary(folder / "dask") == summary(folder / "serial")
    assert len(cluster.workers) == 2  # the user's cluster stays up
    # a LocalCluster listens on this machine only
    assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    assert all(w.startswith("tcp://127.0.0.1:") for w in cluster.scheduler.workers)


def test_dask_task_whose_worker_dies_fails_that_input_alone(inputs, cluster):
    from coordfit.excel_addin.batch import plan_batch
    from coordfit.excel_addin.dask_batch import run_on_dask

    folder, items = inputs
    plan = plan_batch(items, folder / "out")
    (folder / "out").mkdir()
    rows = [None] * len(plan.jobs)
    # dask retries a task whose worker died (allowed-failures, 3 by default); the input
    # that kills every worker it meets fails alone, and as a worker holds one input at a
    # time, no other input is lost with it. One retry here, to keep the test short.
    assert cluster.scheduler.allowed_failures == 3
    assert cluster.scheduler.WORKER_SATURATION == 1.0
    cluster.scheduler.allowed_failures = 1
    with time_limit(DASK_SECONDS):
        run_on_dask(plan.jobs, _dies_on_fail, rows, lambda: None,
                    scheduler=cluster.scheduler_address)
    assert [r["status"] for r in rows] == ["ok", "error", "ok", "ok", "error"], [
        r["message"] for r in rows]
    assert rows[1]["message"] == (
        "the process working on this input ended unexpectedly (dask: KilledWorker); no report "
        "is listed for it: run it again, and report it with this input if it happens again")


def test_scheduler_needs_the_dask_executor(inputs):
    folder, items = inputs
    result = run_batch_cli(items, folder / "out", "--scheduler", "tcp://127.0.0.1:1",
                           seconds=20)
    assert result.exit_code == 2
    assert result.stderr == "coordfit: error: --scheduler goes with --executor dask\n"
    assert not (folder / "out").exists()


def test_unreachable_scheduler_is_one_message(inputs, monkeypatch):
    from coordfit.excel_addin import dask_batch

    monkeypatch.setattr(dask_batch, "CONNECT_SECONDS", 1)
    folder, items = inputs
    result = run_batch_cli(items, folder / "out", "--executor", "dask", "--scheduler",
                           "tcp://127.0.0.1:1", seconds=30)
    assert result.exit_code == 2
    assert result.stderr == (
        "coordfit: error: tcp://127.0.0.1:1: cannot reach the dask scheduler (Timed out "
        "trying to connect to tcp://127.0.0.1:1 after 1 s): check the address and that the "
        "scheduler runs\n")
    assert not list((folder / "out").iterdir())  # no report, no summary


def test_a_task_of_several_inputs_whose_worker_dies_is_run_again_an_input_a_task(
        inputs, cluster, monkeypatch):
    """In a large batch a task runs several inputs; when its worker dies, its inputs run
    again one a task, and only the input that kills every worker it meets fails."""
    from coordfit.excel_addin import dask_batch
    from coordfit.excel_addin.batch import plan_batch

    folder, items = inputs
    workbooks = items[:3] * 4  # pass, fail, plain: 12 inputs, each report of its own
    copies = []
    for k, item in enumerate(workbooks):
        copy = folder / f"{k:02d}_{Path(item).name}"
        copy.write_bytes(Path(item).read_bytes())
        copies.append(str(copy))
    monkeypatch.setattr(dask_batch, "MAX_INPUTS_PER_TASK", 3)
    assert dask_batch.inputs_per_task(len(copies), 2) == 2
    # tasks of two inputs: each copy of fail.xlsx shares its task with a good input
    plan = plan_batch(copies, folder / "out")
    (folder / "out").mkdir()
    rows = [None] * len(plan.jobs)
    cluster.scheduler.allowed_failures = 0  # a died task is not retried by dask
    with time_limit(DASK_SECONDS):
        dask_batch.run_on_dask(plan.jobs, _dies_on_fail_copy, rows, lambda: None,
                               scheduler=cluster.scheduler_address)
    statuses = [r["status"] for r in rows]
    assert statuses == ["ok", "error", "ok"] * 4, [r["message"] for r in rows]
    assert all("KilledWorker" in rows[k]["message"] for k in (1, 4, 7, 10))
    assert sorted(p.name for p in (folder / "out").glob("*_report.xlsx")) == sorted(
        f"{Path(c).stem}_report.xlsx" for c, s in zip(copies, statuses) if s == "ok")


def _dies_on_fail_copy(job):
    """A task whose worker dies on a copy of fail.xlsx."""
    from coordfit.excel_addin.batch import run_job_row
    from coordfit.excel_addin.settings import defaults

    if Path(job.first).name.endswith("_fail.xlsx"):
        os.kill(os.getpid(), signal.SIGKILL)
    return run_job_row(job, settings=defaults(), force=False)
