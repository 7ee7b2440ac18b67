"""``coordfit batch --executor dask --scheduler ADDRESS``: an address that is not a
scheduler's is refused before anything is written, something else listening there is
one message in a bounded time, and multiprocessing's resource tracker dying under a
batch leaves the standard error clean."""
import contextlib
import http.server
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from multiprocessing import resource_tracker

import pytest
import test_bad_input_corpus as corpus
from test_bad_input_corpus import M_TEXT, PAIR, R_TEXT, digest, run_case, time_limit

from coordfit.excel_addin import dask_batch

pytest.importorskip("distributed")

GIVE = ("give the address of a running dask scheduler, tcp://HOST:PORT (such as "
        "tcp://10.0.0.5:8786)")
BATCH = ["batch", "{d}/m.csv,{d}/r.csv", "-o", "{d}/out", "--executor", "dask"]
SERVER_SECONDS = 20  # a test server stops by itself after this long
DASK_SECONDS = 120  # a LocalCluster's start and stop included, on a busy machine


def scheduler_case(tmp_path, address):
    """``coordfit batch`` of one pair on the scheduler at ``address``: (code, stdout,
    stderr), the inputs checked unchanged and stderr free of tracebacks."""
    return run_case(tmp_path, PAIR, [*BATCH, "--scheduler", address])


# ---------------------------------------------------------------------- the address
@pytest.mark.parametrize("address, reason", [
    ("not a url", "'not a url': it is not HOST:PORT"),
    ("", "'': the address is empty"),
    ("   ", "'   ': the address is empty"),
    ("tcp://", "tcp://: it names no host"),
    ("tcp://:8786", "tcp://:8786: it names no host"),
    ("tcp://127.0.0.1:notaport", "tcp://127.0.0.1:notaport: it is not HOST:PORT with a port "
                                 "from 1 to 65535"),
    ("tcp://127.0.0.1:99999", "tcp://127.0.0.1:99999: it is not HOST:PORT with a port from "
                              "1 to 65535"),
    ("tcp://::1:8786", "tcp://::1:8786: it is not HOST:PORT with a port from 1 to 65535"),
    ("127.0.0.1", "127.0.0.1: it names no port"),
    ("inproc://x", "inproc://x: coordfit connects to a scheduler by tcp:// (or tls://), not "
                   "inproc://"),
    ("ucx://127.0.0.1:8786", "ucx://127.0.0.1:8786: coordfit connects to a scheduler by "
                             "tcp:// (or tls://), not ucx://"),
])
def test_an_address_that_is_not_a_schedulers_is_refused_before_writing(tmp_path, address,
                                                                        reason):
    code, out, err = scheduler_case(tmp_path, address)
    assert code == 2
    assert err == f"coordfit: error: --scheduler {reason}: {GIVE}\n"
    assert out == ""
    assert not (tmp_path / "out").exists()


def test_tls_without_dask_tls_configuration_says_so(tmp_path):
    code, _, err = scheduler_case(tmp_path, "tls://127.0.0.1:8786")
    assert code == 2
    assert err == ("coordfit: error: --scheduler tls://127.0.0.1:8786: tls:// needs dask's TLS "
                   "configuration (distributed.comm.tls: ca-file, client.cert and client.key): "
                   "set it, or give a tcp:// address\n")
    assert not (tmp_path / "out").exists()


def test_a_checked_address_is_what_distributed_connects_to():
    assert dask_batch.checked_scheduler("127.0.0.1:8786") == "tcp://127.0.0.1:8786"
    assert dask_batch.checked_scheduler(" tcp://[::1]:8786 ") == "tcp://[::1]:8786"
    assert dask_batch.checked_scheduler("tcp://scheduler.example.org:08786") == (
        "tcp://scheduler.example.org:8786")


def test_the_refusal_names_no_command_line_flag():
    """The application layer's own message; the command line puts its option in front."""
    with pytest.raises(dask_batch.SchedulerError) as refused:
        dask_batch.checked_scheduler("not a url")
    assert str(refused.value) == f"dask scheduler address 'not a url': it is not HOST:PORT: {GIVE}"
    assert refused.value.why == f"it is not HOST:PORT: {GIVE}"


# ---------------------------------------------------------------------- what answers there
@contextlib.contextmanager
def local_server(answer):
    """A TCP server on 127.0.0.1 that calls ``answer(connection)`` for each client, for
    SERVER_SECONDS at most; yields its port, and stops on leaving."""
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(0.2)
    stop = threading.Event()
    held = []

    def serve():
        deadline = time.monotonic() + SERVER_SECONDS
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                conn, _ = listener.accept()
            except OSError:  # no client within 0.2 s (socket.timeout), or closed
                continue
            held.append(conn)
            with contextlib.suppress(OSError):
                answer(conn)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield listener.getsockname()[1]
    finally:
        stop.set()
        thread.join(SERVER_SECONDS)
        for conn in held:
            conn.close()
        listener.close()


def random_bytes(conn):
    conn.sendall(os.urandom(4096))


def closes(conn):
    conn.close()


def says_nothing(conn):
    pass  # the connection stays open until the server stops


class QuietHandler(http.server.BaseHTTPRequestHandler):
    """A web server's answers, without its log lines."""

    timeout = SERVER_SECONDS

    def log_message(self, format, *args):
        pass


@contextlib.contextmanager
def http_server():
    """An HTTP server on 127.0.0.1 for SERVER_SECONDS at most; yields its port."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), QuietHandler)
    server.daemon_threads = True
    server.handle_error = lambda request, address: None  # a client gone before the answer
    thread = threading.Thread(target=server.serve_forever, args=(0.1,), daemon=True)
    thread.start()
    timer = threading.Timer(SERVER_SECONDS, server.shutdown)
    timer.daemon = True
    timer.start()
    try:
        yield server.server_port
    finally:
        timer.cancel()
        server.shutdown()
        server.server_close()
        thread.join(SERVER_SECONDS)


@pytest.fixture
def short_waits(monkeypatch):
    """One second to take the connection and one to answer."""
    monkeypatch.setattr(dask_batch, "CONNECT_SECONDS", 1)
    monkeypatch.setattr(dask_batch, "ANSWER_SECONDS", 1)


def not_a_scheduler(port, detail):
    return (f"coordfit: error: --scheduler tcp://127.0.0.1:{port}: something listens there, "
            f"but not a dask scheduler ({detail}): {GIVE}\n")


def test_a_port_answering_random_bytes_is_one_message(tmp_path, short_waits):
    """It was a MemoryError of exbibytes: the bytes read as a frame's length."""
    with local_server(random_bytes) as port:
        code, out, err = scheduler_case(tmp_path, f"tcp://127.0.0.1:{port}")
    assert code == 2
    assert err == not_a_scheduler(port, "what it sent is not dask's protocol")
    assert out == "" and not list((tmp_path / "out").iterdir())


@pytest.mark.parametrize("server, detail", [
    (lambda: local_server(closes), "it closed the connection"),
    (lambda: local_server(says_nothing), "it did not answer"),
    (http_server, "it did not answer"),  # it waits for a line end that dask never sends
], ids=["closes", "says-nothing", "http"])
def test_a_port_where_no_scheduler_answers_is_one_message_in_bounded_time(
        tmp_path, short_waits, server, detail):
    started = time.monotonic()
    with server() as port:
        code, _, err = scheduler_case(tmp_path, f"tcp://127.0.0.1:{port}")
    assert time.monotonic() - started < 10
    assert code == 2
    assert err == not_a_scheduler(port, detail)
    assert not list((tmp_path / "out").iterdir())


def test_a_closed_port_is_the_unreachable_message(tmp_path, short_waits):
    with socket.create_server(("127.0.0.1", 0)) as probe:
        port = probe.getsockname()[1]  # free once closed
    code, _, err = scheduler_case(tmp_path, f"tcp://127.0.0.1:{port}")
    assert code == 2
    assert err == (f"coordfit: error: tcp://127.0.0.1:{port}: cannot reach the dask scheduler "
                   f"(Timed out trying to connect to tcp://127.0.0.1:{port} after 1 s): check "
                   "the address and that the scheduler runs\n")


# ---------------------------------------------------------------------- on a cluster
@pytest.fixture
def dask_time_limit(monkeypatch):
    """The corpus's cases get a LocalCluster's time."""
    monkeypatch.setattr(corpus, "time_limit", lambda seconds=DASK_SECONDS: time_limit(seconds))


@pytest.mark.slow
def test_a_workers_address_is_not_its_schedulers(tmp_path, dask_time_limit):
    with time_limit(DASK_SECONDS):
        cluster = dask_batch.start_local_cluster(1, str(tmp_path / "scratch"))
    try:
        worker = next(iter(cluster.scheduler.workers))
        code, _, err = scheduler_case(tmp_path, worker)
    finally:
        cluster.close()
    assert code == 2
    assert err == (f"coordfit: error: --scheduler {worker}: something listens there, but not a "
                   f"dask scheduler (a dask Worker): {GIVE}\n")


def summary_line(folder, n):
    return f"{n} of {n} inputs done; summary: {folder}/summary.xlsx, {folder}/summary.csv\n"


def batch_done(out, folder, n):
    """The batch's standard output: the summary line, then each input's verdict (these
    inputs have no tolerance and nothing to reject: PASS)."""
    first, *verdicts = out.splitlines(keepends=True)
    return (first == summary_line(folder, n) and len(verdicts) == n
            and all(v.rstrip().endswith(": PASS") for v in verdicts))


def kill_tracker():
    os.kill(resource_tracker._resource_tracker._pid, signal.SIGKILL)


def tracker_output(capfd):
    """What the resource tracker wrote on this process's standard error: stopped, it
    reads what it was sent to the end first."""
    resource_tracker._resource_tracker._stop()
    return capfd.readouterr().err


DASK_PAIRS = {**PAIR, "m2.csv": M_TEXT, "r2.csv": R_TEXT}
DASK_BATCH = ["batch", "{d}/m.csv,{d}/r.csv", "{d}/m2.csv,{d}/r2.csv", "-o", "{d}/out",
              "--executor", "dask", "--jobs", "2"]


@pytest.mark.slow
def test_the_tracker_killed_during_a_dask_batch_prints_nothing(tmp_path, capfd, monkeypatch,
                                                               dask_time_limit):
    """Twelve KeyError tracebacks were printed: the cluster's two workers hold six
    semaphores each, which a relaunched tracker never saw."""
    monkeypatch.delenv("COORDFIT_DEBUG", raising=False)
    real = dask_batch._run_tasks

    def killed_first(*args):  # the cluster is up, its semaphores registered
        kill_tracker()
        return real(*args)

    monkeypatch.setattr(dask_batch, "_run_tasks", killed_first)
    code, out, err = run_case(tmp_path, DASK_PAIRS, DASK_BATCH)
    assert code == 0 and err == ""
    assert batch_done(out, tmp_path / "out", 2), out
    assert "Traceback" not in tracker_output(capfd)


@pytest.mark.slow
def test_the_tracker_killed_before_a_dask_batch_prints_nothing(tmp_path, capfd, monkeypatch,
                                                               dask_time_limit):
    monkeypatch.delenv("COORDFIT_DEBUG", raising=False)
    resource_tracker.ensure_running()
    kill_tracker()
    code, out, err = run_case(tmp_path, DASK_PAIRS, DASK_BATCH)
    assert code == 0 and err == ""
    assert batch_done(out, tmp_path / "out", 2), out
    output = tracker_output(capfd)
    assert "Traceback" not in output and "KeyError" not in output


KILLS_THE_TRACKER = """
import multiprocessing, os, signal, sys, threading, time
from multiprocessing import resource_tracker

def kill_tracker():
    deadline = time.monotonic() + 60
    while resource_tracker._resource_tracker._pid is None and time.monotonic() < deadline:
        time.sleep(0.01)
    os.kill(resource_tracker._resource_tracker._pid, signal.SIGKILL)

multiprocessing.set_start_method("forkserver")
threading.Thread(target=kill_tracker, daemon=True).start()
from coordfit.excel_addin.frontends.cli import main
main(sys.argv[1:])
"""


@pytest.mark.slow
def test_the_tracker_killed_during_a_process_pool_batch_prints_nothing(tmp_path):
    """Under the forkserver start method (Python 3.14's default on Linux) or spawn
    (macOS), the progress bar's lock was a semaphore the tracker had to know."""
    names = ["m.csv", "r.csv", "m2.csv", "r2.csv"]
    for name in names:
        (tmp_path / name).write_text(M_TEXT if name.startswith("m") else R_TEXT)
    before = {name: digest(tmp_path / name) for name in names}
    env = {k: v for k, v in os.environ.items() if k != "COORDFIT_DEBUG"}
    done = subprocess.run([sys.executable, "-c", KILLS_THE_TRACKER, "batch", "m.csv,r.csv",
                           "m2.csv,r2.csv", "m.csv,r2.csv", "-o", "out", "--jobs", "2"],
                          cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=DASK_SECONDS)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert batch_done(done.stdout, "out", 3), done.stdout
    assert {name: digest(tmp_path / name) for name in names} == before
