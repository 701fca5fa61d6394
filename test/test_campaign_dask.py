"""`microdubins trials --scheduler` on a Dask cluster on loopback: a scheduler and two workers
started here (127.0.0.1 only) and stopped even on failure; the same table as the local run, one
line and exit 2 for a scheduler that cannot be reached, exit 1 with the finished rows kept for a
scheduler lost mid-run (issue 21)."""
from __future__ import annotations

import signal
import socket
from pathlib import Path

import pytest
from test_campaign import FAST, table, write

from helpers import PYTHON, Processes, microdubins_here, stop, wait_for_line, wait_until

pytestmark = pytest.mark.slow
DASK = str(Path(PYTHON).parent / "dask")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cluster(procs: Processes, port: int) -> str:
    """A scheduler on 127.0.0.1:``port`` and two one-thread workers registered with it; its address."""
    address = f"tcp://127.0.0.1:{port}"
    sched = procs.start([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"])
    wait_for_line(sched, "Scheduler at:", 60)
    workers = [procs.start([DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                            "--no-dashboard"]) for _ in range(2)]
    for w in workers:
        wait_for_line(w, "Registered to", 60)
    return address


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("local")
    camp = write(tmp, FAST % 5)
    r = microdubins_here("trials", str(camp), "-o", str(tmp / "out"), "--workers", "1")
    assert r.returncode == 0, r.stderr
    return camp, table(tmp / "out")


def test_two_dask_workers_give_the_local_table(tmp_path, local):
    camp, expected = local
    with Processes() as procs:
        address = cluster(procs, free_port())
        r = microdubins_here("trials", str(camp), "-o", str(tmp_path / "dask"), "--scheduler", address)
    assert r.returncode == 0, r.stderr
    assert table(tmp_path / "dask") == expected and len(expected) == 10


def test_an_unreachable_scheduler_is_one_line_exit_2(tmp_path, local):
    camp, _ = local
    r = microdubins_here("trials", str(camp), "-o", str(tmp_path / "x"), "--scheduler",
                         f"tcp://127.0.0.1:{free_port()}")
    assert r.returncode == 2 and "cannot be reached" in r.stderr and r.stderr.count("\n") == 1, r.stderr


def test_a_scheduler_lost_mid_run_exits_1_with_the_rows_kept(tmp_path, local):
    camp = write(tmp_path, FAST % 200)
    journal = tmp_path / "lost" / "rows.jsonl"
    with Processes() as procs:
        address = cluster(procs, free_port())
        run = procs.start([PYTHON, "-m", "microdubins_ros.cli", "trials", str(camp), "-o", str(tmp_path / "lost"),
                           "--scheduler", address])
        assert wait_until(lambda: journal.is_file() and journal.read_text().count("\n") >= 3, 60)
        procs.procs[0].send_signal(signal.SIGKILL)  # the scheduler
        code, _, err = stop(run, 0, 60)
    assert code == 1 and "lost the Dask scheduler" in err and "Traceback" not in err, err
    kept = table(tmp_path / "lost")
    assert 3 <= len(kept) < 400
