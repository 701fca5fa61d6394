"""Campaign speed (issue 21): trials per second, the speed-up over real time, local workers and Dask.

    .venv/bin/python bench/bench_campaign.py [--campaign bench/campaign_target.yaml] [--trials 100]
                                             [--workers 1 2] [--dask 1 2] [--big 1000]

Runs ``microdubins trials`` (as a user does, one process per run) on the campaign with its
``trials:`` replaced by ``--trials``: once per ``--workers`` count (a local process pool) and
once per ``--dask`` count (a ``dask scheduler`` and that many one-thread ``dask worker``
processes started here on 127.0.0.1 and stopped after), then, with ``--big N``, N trials on
the largest local pool.  For each run: the wall time of the command, trials per second, the
speed-up over real time per core (the trials' summed sim time over their summed wall time in the
workers) and overall (summed sim time over the command's wall time), and whether its table is
the first run's (every column but the wall-time ones).  Figures: docs/benchmarks.md.
"""
from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
PYTHON = sys.executable
DASK = str(Path(PYTHON).parent / "dask")


def table(folder: Path) -> list[dict]:
    """The results without the wall-time columns, sorted by (point, seed, trial)."""
    import pyarrow.parquet as pq

    from microdubins_ros.core.campaign import WALL_COLUMNS
    rows = pq.read_table(folder / "results.parquet").to_pylist()
    return sorted(({k: v for k, v in r.items() if k not in WALL_COLUMNS} for r in rows),
                  key=lambda r: (r["point"], r["seed"], r["trial"]))


def run(campaign: Path, out: Path, where: list[str]) -> tuple[float, list[dict], float, float]:
    """(command wall time [s], table, summed sim time [s], summed worker wall time [s])."""
    import pyarrow.parquet as pq
    t0 = time.perf_counter()
    subprocess.run([PYTHON, "-m", "microdubins_ros.cli", "trials", str(campaign), "-o", str(out), *where],
                   check=True, cwd=ROOT, stdout=subprocess.DEVNULL, timeout=7200)
    wall = time.perf_counter() - t0
    rows = pq.read_table(out / "results.parquet").to_pylist()
    return wall, table(out), sum(r["sim_total_s"] for r in rows), sum(r["wall_s"] for r in rows)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_cluster(workers: int) -> tuple[str, list[subprocess.Popen[bytes]]]:
    """A scheduler and ``workers`` one-thread workers on 127.0.0.1, each registered."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tempfile.mkdtemp(prefix="dask_")
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stderr=open(f"{logs}/scheduler", "wb"))]
    procs += [subprocess.Popen([DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                                "--no-dashboard"], stderr=open(f"{logs}/worker{k}", "wb")) for k in range(workers)]
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if all("Registered to" in Path(f"{logs}/worker{k}").read_text() for k in range(workers)):
            return address, procs
        time.sleep(0.2)
    stop_cluster(procs)
    raise RuntimeError(f"the Dask workers did not register (logs: {logs})")


def stop_cluster(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in reversed(procs):
        p.terminate()
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaign", default=str(ROOT / "bench" / "campaign_target.yaml"))
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--dask", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--big", type=int, default=0, help="then this many trials on the largest local pool")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    src = Path(args.campaign)
    data = yaml.safe_load(src.read_text())
    if isinstance(data.get("base"), str) and (src.parent / data["base"]).is_file():
        data["base"] = str((src.parent / data["base"]).resolve())

    def campaign(trials: int) -> Path:
        path = work / f"{src.stem}_{trials}.yaml"
        path.write_text(yaml.safe_dump({**data, "trials": trials}, sort_keys=False))
        return path
    print(f"campaign {src.name}, {args.trials} trials per run; load average before: "
          f"{', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print("| run | trials | wall [s] | trials/s | speed-up per core | speed-up overall | table as the first run's |")
    print("|---|---|---|---|---|---|---|")
    first = None
    runs = [(f"--workers {n}", ["--workers", str(n)], None) for n in args.workers]
    runs += [(f"Dask, {n} worker{'s' if n > 1 else ''}", None, n) for n in args.dask]
    for label, where, dask in runs:
        procs: list[subprocess.Popen[bytes]] = []
        try:
            if dask is not None:
                address, procs = start_cluster(dask)
                where = ["--scheduler", address]
            assert where is not None
            wall, rows, sim, worker = run(campaign(args.trials), work / label.replace(" ", "_"), where)
        finally:
            stop_cluster(procs)
        first = rows if first is None else first
        print(f"| {label} | {len(rows)} | {wall:.1f} | {len(rows) / wall:.2f} | {sim / worker:.1f}× | "
              f"{sim / wall:.1f}× | {'yes' if rows == first else 'NO'} |", flush=True)
    if args.big:
        n = max(args.workers or [os.cpu_count() or 1])
        wall, rows, sim, worker = run(campaign(args.big), work / "big", ["--workers", str(n)])
        print(f"| --workers {n} | {len(rows)} | {wall:.1f} | {len(rows) / wall:.2f} | {sim / worker:.1f}× | "
              f"{sim / wall:.1f}× | (another campaign) |")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
