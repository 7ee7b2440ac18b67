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

A worker runs one task at a time and holds no other in waiting (the scheduler's
``worker-saturation`` is 1.0 on the LocalCluster; set it so on a cluster of your
own). A task runs one input, or several in a large batch (:func:`inputs_per_task`,
so that dask's cost per task is shared); a task of several whose worker died is run
again one input a task, so a worker's death fails only the input it was running.

A scheduler's address is checked before anything is written
(:func:`checked_scheduler`), and the scheduler is asked who it is before the batch
trusts it: an address where nothing listens, or where something else answers (a web
server, a dask worker), is one message, in a bounded time.

Examples
--------
>>> local_cluster_options(2)["host"], local_cluster_options(2)["n_workers"]
('127.0.0.1', 2)
"""
from __future__ import annotations

import asyncio
import logging
import math
import os
import re
import tempfile
import threading
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING

from ..engine.errors import InputError
from ..engine.stderr import stderr_to_null
from .jobs import library_warnings_hidden
from .present.summary_layout import died_row

if TYPE_CHECKING:
    from dask.distributed import LocalCluster

    from .batch_job import Job

CONNECT_SECONDS = 10  # an address that takes no connection in this time is reported
ANSWER_SECONDS = 5  # and one that takes it, but gives no scheduler's answer, in this more
SCHEMES = ("tcp", "tls")  # the comms a scheduler on another machine listens on
GIVE_ADDRESS = ("give the address of a running dask scheduler, tcp://HOST:PORT (such as "
                "tcp://10.0.0.5:8786)")


class SchedulerError(InputError):
    """An address that is not one of a dask scheduler, or where something that is not
    a scheduler answers.

    Attributes
    ----------
    address : str
        The address as given.
    why : str
        The reason and what to give instead, for a front end that names the address
        its own way (the command line's option).
    """

    def __init__(self, address: str, why: str):
        super().__init__(f"dask scheduler address {address!r}: {why}")
        self.address = address
        self.why = why


def local_cluster_options(workers: int) -> dict:
    """A LocalCluster of ``workers`` single-threaded processes, reachable from this
    machine only, without a dashboard, its logs kept for errors."""
    return {"n_workers": max(1, workers), "threads_per_worker": 1, "processes": True,
            "host": "127.0.0.1", "dashboard_address": None,
            "silence_logs": logging.ERROR}


SCHEDULER_CONFIG = {"distributed.scheduler.worker-saturation": 1.0,
                    "distributed.worker.multiprocessing-method": "forkserver"}
# imported once by multiprocessing's fork server, so each worker forked from it starts
# with them (a spawned worker imported them anew: about half a second on each)
WORKER_PRELOAD = ["distributed", "numpy", "openpyxl", "coordfit.excel_addin.batch",
                  "coordfit.excel_addin.reports", "coordfit.excel_addin.files.report"]


def start_local_cluster(workers: int, scratch: str | None = None) -> LocalCluster:
    """A LocalCluster (:func:`local_cluster_options`) whose scheduler hands each worker
    one task at a time; its workers are forked from a server that has imported
    :data:`WORKER_PRELOAD` (on systems without fork, spawned); their scratch files go
    to the folder ``scratch``."""
    import multiprocessing

    import dask
    from dask.distributed import LocalCluster

    config = dict(SCHEDULER_CONFIG)
    if "forkserver" in multiprocessing.get_all_start_methods():
        from distributed.utils import get_mp_context

        with dask.config.set(config):
            get_mp_context()  # distributed's own preload first, ours after it
        multiprocessing.get_context("forkserver").set_forkserver_preload(WORKER_PRELOAD)
    else:
        config.pop("distributed.worker.multiprocessing-method")
    with dask.config.set(config):
        return LocalCluster(**local_cluster_options(workers), local_directory=scratch)


def checked_scheduler(address: str) -> str:
    """The address of a scheduler as dask.distributed connects to it (``tcp://`` when
    it names no scheme, the port as a number), checked without connecting.

    Raises
    ------
    SchedulerError
        ``address`` is not ``SCHEME://HOST:PORT`` with a scheme of :data:`SCHEMES`, a
        host and a port from 1 to 65535, or it is ``tls://`` without dask's TLS
        configuration.
    InputError
        dask.distributed is not installed.
    """
    _distributed()
    from distributed.comm.addressing import parse_address, parse_host_port, unparse_host_port

    def refused(reason: str) -> SchedulerError:
        return SchedulerError(address, f"{reason}: {GIVE_ADDRESS}")

    text = address.strip()
    if not text:
        raise refused("the address is empty")
    scheme, location = parse_address(text)
    if scheme not in SCHEMES:
        raise refused(f"coordfit connects to a scheduler by tcp:// (or tls://), not {scheme}://")
    try:
        host, port = parse_host_port(location, default_port=0)
    except ValueError:  # a port that is not a whole number, an IPv6 host without brackets
        raise refused("it is not HOST:PORT with a port from 1 to 65535") from None
    if not host:
        raise refused("it names no host")
    if not re.fullmatch(r"[\w.%:-]+", host):
        raise refused("it is not HOST:PORT")
    if ":" not in location.rpartition("]")[2]:
        raise refused("it names no port")
    if not 0 < port < 65536:
        raise refused("it is not HOST:PORT with a port from 1 to 65535")
    if scheme == "tls" and _connection_args()["ssl_context"] is None:
        raise SchedulerError(address, "tls:// needs dask's TLS configuration "
                             "(distributed.comm.tls: ca-file, client.cert and client.key): "
                             "set it, or give a tcp:// address")
    return f"{scheme}://{unparse_host_port(host, port)}"


def _distributed() -> None:
    """Raises InputError when dask.distributed is not installed."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise InputError("the dask executor needs dask.distributed, which is not installed: "
                         "pip install 'coordfit[dask]'") from None


def _connection_args() -> dict:
    """What a client connects with: the TLS context of dask's configuration, if any."""
    from distributed.security import Security

    return Security().get_connection_args("client")


def _ask_scheduler(address: str, given: str) -> None:
    """Connect to ``address`` and ask who answers; refuses anything but a scheduler,
    in at most CONNECT_SECONDS + ANSWER_SECONDS.

    A sync :class:`~dask.distributed.Client` bounds the connection but not the
    handshake after it: a peer that takes the connection and then says nothing (or a
    length that never comes) would hold it for ever, one that sends other bytes
    fails it with whatever those bytes decode to (a MemoryError of exbibytes).

    Raises
    ------
    SchedulerError
        Something that is not a scheduler answers, or takes the connection and says
        nothing.
    InputError
        Nothing takes the connection.
    """
    async def identity():
        from distributed.comm import connect

        comm = await connect(address, timeout=CONNECT_SECONDS, **_connection_args())
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    answers: list = []

    def ask() -> None:
        try:
            answers.append(asyncio.run(asyncio.wait_for(identity(),
                                                        CONNECT_SECONDS + ANSWER_SECONDS)))
        except Exception as exc:  # whatever a peer sends, or does not send, ends here
            answers.append(exc)

    # a thread and an event loop of its own: the caller's thread may run one (a notebook)
    asker = threading.Thread(target=ask, name="coordfit-ask-scheduler", daemon=True)
    asker.start()
    asker.join()
    answer = answers[0]
    if isinstance(answer, Exception):
        raise _not_reached(given, answer)
    kind = answer.get("type") if isinstance(answer, dict) else None
    if kind != "Scheduler":
        raise _not_a_scheduler(given, f"a dask {kind}" if isinstance(kind, str) and kind
                               else "its answer is not a scheduler's")


def _not_reached(given: str, exc: Exception) -> InputError:
    """The error for a failed connection to the scheduler at ``given``."""
    from distributed.comm import CommClosedError

    if isinstance(exc, asyncio.TimeoutError):  # before OSError, which it is too
        return _not_a_scheduler(given, "it did not answer")
    if isinstance(exc, CommClosedError):  # after the connection: distributed retries before
        return _not_a_scheduler(given, "it closed the connection")
    if isinstance(exc, OSError):  # nothing takes the connection (distributed raises OSError)
        return _unreachable(given, exc)
    return _not_a_scheduler(given, "what it sent is not dask's protocol")


def _unreachable(source: str, exc: OSError) -> InputError:
    return InputError(f"cannot reach the dask scheduler ({exc}): check the address and that "
                      "the scheduler runs", source=source)


def _not_a_scheduler(given: str, detail: str) -> SchedulerError:
    return SchedulerError(given, f"something listens there, but not a dask scheduler "
                                 f"({detail}): {GIVE_ADDRESS}")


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
    SchedulerError
        ``scheduler`` is not a scheduler's address (:func:`checked_scheduler`), or
        what answers there is not a scheduler.
    InputError
        dask.distributed is not installed, or the scheduler cannot be reached.
    """
    _distributed()
    from dask.distributed import Client

    if scheduler is not None:
        address = checked_scheduler(scheduler)
        _ask_scheduler(address, scheduler)
    with tempfile.TemporaryDirectory(prefix="coordfit-dask-") as scratch:
        cluster = None
        if scheduler is None:
            try:
                cluster = start_local_cluster(workers, scratch)
                client = Client(cluster)
            except OSError as exc:
                if cluster is not None:
                    cluster.close()
                raise _unreachable("LocalCluster", exc) from None
        else:
            try:
                client = Client(address, timeout=CONNECT_SECONDS)
            except Exception as exc:  # it answered as a scheduler a moment ago
                raise _not_reached(scheduler, exc) from None
        _run_tasks(client, cluster, jobs, work, rows, done)


TASKS_PER_WORKER = 4  # tasks a worker gets of a batch at least: the load stays balanced
MAX_INPUTS_PER_TASK = 8  # and at most this many inputs go into one task


def inputs_per_task(inputs: int, workers: int) -> int:
    """How many inputs one task runs: small batches one each, large ones several, so that
    dask's cost per task (scheduling, a round trip, serialising) is shared.

    Examples
    --------
    >>> inputs_per_task(5, 2), inputs_per_task(40, 2), inputs_per_task(1000, 2)
    (1, 5, 8)
    """
    share = math.ceil(inputs / (max(1, workers) * TASKS_PER_WORKER))
    return max(1, min(MAX_INPUTS_PER_TASK, share))


def _run_tasks(client, cluster, jobs, work, rows, done) -> None:
    """Submit the inputs as tasks of :func:`inputs_per_task` inputs each and fill their
    rows as they finish; a task of several inputs whose worker died is run again one
    input a task, so that only the input that kills its worker fails. The client, and
    the cluster when it is this batch's own, are closed at the end (on a stop too)."""
    from dask.distributed import as_completed

    task = _Quiet(work)
    workers = len(client.scheduler_info().get("workers", {})) or 1
    size = inputs_per_task(len(jobs), workers)
    futures: dict = {}
    try:
        for start in range(0, len(jobs), size):
            indices = list(range(start, min(start + size, len(jobs))))
            futures[client.submit(task, [jobs[i] for i in indices], pure=False)] = indices
        pending = as_completed(futures)
        for future in pending:
            indices = futures[future]
            try:
                for index, row in zip(indices, future.result()):
                    rows[index] = row
                    done()
            except Exception as exc:  # the task's worker died (KilledWorker) or was lost
                if len(indices) > 1:  # one input a task: find the one that kills
                    for index in indices:
                        again = client.submit(task, [jobs[index]], pure=False)
                        futures[again] = [index]
                        pending.add(again)
                else:
                    rows[indices[0]] = died_row(jobs[indices[0]],
                                                how=f"dask: {type(exc).__name__}")
                    done()
            future.release()  # its rows are here: never computed again for a lost worker
            if cluster is not None:
                _replace_lost_tracker()
    finally:
        if futures:
            client.cancel(list(futures))
        client.close()
        if cluster is not None:
            _replace_lost_tracker()
            cluster.close()


def _replace_lost_tracker() -> None:
    """Start multiprocessing's resource tracker again, its output on the null device,
    when it died while this batch's LocalCluster runs (unless COORDFIT_DEBUG is set).

    The cluster's worker processes are spawned, with semaphores this process
    registers with the tracker (six per worker). A tracker that died is started again
    by the next registration or release, and a new one told to release semaphores it
    never saw prints a KeyError traceback for each, as the workers stop; this process
    removes the semaphores all the same. Started here first, the new tracker's
    complaints go nowhere.
    """
    if os.environ.get("COORDFIT_DEBUG"):
        return
    from multiprocessing import resource_tracker

    tracker = getattr(resource_tracker, "_resource_tracker", None)
    alive = getattr(tracker, "_check_alive", None)
    if alive is None or getattr(tracker, "_fd", None) is None or alive():
        return
    with stderr_to_null(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "resource_tracker: process died unexpectedly"
        tracker.ensure_running()  # type: ignore[union-attr]  # alive() exists: so does it


class _Quiet:
    """``work`` over the inputs of a task, their rows in order: library warnings stay
    hidden unless COORDFIT_DEBUG is set, as on the command line (a dask worker does not
    inherit the parent's filters)."""

    def __init__(self, work):
        self.work = work

    def __call__(self, jobs):
        with library_warnings_hidden():
            return [self.work(job) for job in jobs]
