"""A batch on dask.distributed: each input one task, on a cluster or a LocalCluster.

This is the ``--executor dask`` of ``coordfit batch`` (install with
``pip install coordfit[dask]``). The tasks run :func:`coordfit.excel_addin.batch.run_job_row`,
the function of a local run, so the rows, their order, the exit codes and the
per-input failure rules are the same: an input's error is its row, and a task
whose worker died (dask retries it on another worker up to its
``distributed.scheduler.allowed-failures`` times) fails that input alone.

On a cluster of several machines the workers write the reports themselves: the
inputs and the output folder must be at the same paths on every worker (a shared
file system).

A worker runs one input at a time and holds no other in waiting (the scheduler's
``worker-saturation`` is 1.0 on the LocalCluster; set it so on a cluster of your
own), so a worker's death implicates only the input it was running.

Examples
--------
>>> local_cluster_options(2)["host"], local_cluster_options(2)["n_workers"]
('127.0.0.1', 2)
"""
from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable
from typing import TYPE_CHECKING

from coordfit.engine.errors import InputError
from coordfit.excel_addin.jobs import library_warnings_hidden
from coordfit.excel_addin.present.summary_layout import died_row

if TYPE_CHECKING:
    from dask.distributed import LocalCluster

    from coordfit.excel_addin.batch import Job

CONNECT_SECONDS = 30  # a scheduler that does not answer in this time is reported


def local_cluster_options(workers: int) -> dict:
    """A LocalCluster of ``workers`` single-threaded processes, reachable from this
    machine only, without a dashboard, its logs kept for errors."""
    return {"n_workers": max(1, workers), "threads_per_worker": 1, "processes": True,
            "host": "127.0.0.1", "dashboard_address": None,
            "silence_logs": logging.ERROR}


SCHEDULER_CONFIG = {"distributed.scheduler.worker-saturation": 1.0}


def start_local_cluster(workers: int, scratch: str | None = None) -> LocalCluster:
    """A LocalCluster (:func:`local_cluster_options`) whose scheduler hands each worker
    one input at a time; its workers' scratch files go to the folder ``scratch``."""
    import dask
    from dask.distributed import LocalCluster

    with dask.config.set(SCHEDULER_CONFIG):
        return LocalCluster(**local_cluster_options(workers), local_directory=scratch)


def run_on_dask(jobs: list[Job], work: Callable[[Job], dict], rows: list,
                done: Callable[[], object], *, scheduler: str | None = None,
                workers: int = 1) -> None:
    """Fill ``rows`` (in the order of ``jobs``) with ``work(job)`` run as dask tasks.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``); without one a
        LocalCluster of ``workers`` processes is started, and stopped at the end.
    done : callable
        Called once per finished input (the progress bar).

    Raises
    ------
    InputError
        dask.distributed is not installed, or the scheduler cannot be reached.
    """
    try:
        from dask.distributed import Client
    except ImportError:
        raise InputError("the dask executor needs dask.distributed, which is not installed: "
                         "pip install 'coordfit[dask]'") from None
    with tempfile.TemporaryDirectory(prefix="coordfit-dask-") as scratch:
        cluster = None
        try:
            if scheduler is None:
                cluster = start_local_cluster(workers, scratch)
                client = Client(cluster)
            else:
                client = Client(scheduler, timeout=CONNECT_SECONDS)
        except OSError as exc:  # the address does not answer (distributed raises OSError)
            if cluster is not None:
                cluster.close()
            raise InputError(f"cannot reach the dask scheduler ({exc}): check the address "
                             "and that the scheduler runs",
                             source=scheduler or "LocalCluster") from None
        _run_tasks(client, cluster, jobs, work, rows, done)


def _run_tasks(client, cluster, jobs, work, rows, done) -> None:
    """Submit every input as a task and fill its row as it finishes; the client, and
    the cluster when it is this batch's own, are closed at the end (on a stop too)."""
    from dask.distributed import as_completed

    futures = {}
    try:
        task = _Quiet(work)
        for index, job in enumerate(jobs):
            futures[client.submit(task, job, pure=False)] = index
        for future in as_completed(futures):
            index = futures[future]
            try:
                rows[index] = future.result()
            except Exception as exc:  # the task's worker died (KilledWorker) or was lost
                rows[index] = died_row(jobs[index], how=f"dask: {type(exc).__name__}")
            future.release()  # its row is here: never computed again for a lost worker
            done()
    finally:
        if futures:
            client.cancel(list(futures))
        client.close()
        if cluster is not None:
            cluster.close()


class _Quiet:
    """``work`` as a task: library warnings stay hidden unless COORDFIT_DEBUG is set,
    as on the command line (a dask worker does not inherit the parent's filters)."""

    def __init__(self, work):
        self.work = work

    def __call__(self, job):
        with library_warnings_hidden():
            return self.work(job)
