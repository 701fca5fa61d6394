"""Run a campaign: many seeded closed-loop trials without ROS, swept over rig parameters.

    microdubins trials CAMPAIGN.yaml [-o RESULTS_DIR] [--workers N | --scheduler ADDRESS]
                                     [--json] [--plot] [--resume]

Each trial runs on the ROS-free closed-loop runner (``core.closed_loop``: the nodes' simulator,
camera detector, tracker and planner code on a virtual clock; a base config with a rendered
camera, e.g. camera_sim, renders and detects every frame); the file format is in
docs/campaigns.md.  The
trials run in a process pool (``--workers``, default the CPU count) or on an existing Dask
cluster (``--scheduler tcp://HOST:8786``); either way a trial depends only on its seeds, so the
tables are the same (but for the wall-time columns).  Every finished trial is appended to
RESULTS_DIR/rows.jsonl at once: Ctrl-C keeps them (the tables are written from them) and
``--resume`` runs only the trials not there yet.  Output: results.parquet, results.csv,
summary.md (one row per sweep point; printed, or ``--json``) and with ``--plot`` one PNG per
swept parameter.  Needs the ``campaign`` extra (pyarrow, tqdm; dask[distributed] for
``--scheduler``).  Exit 0; 2 for a bad campaign, an unreachable scheduler, a results folder that
cannot be written; 1 for a scheduler lost mid-run; 130 after Ctrl-C (finished rows kept).
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import importlib.util
import json
import math
import multiprocessing
import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..core.blas_threads import single_blas_thread
from ..core.campaign import (
    COLUMNS,
    Campaign,
    CampaignError,
    TrialSpec,
    read_campaign,
    run_trial,
    summary,
    summary_table,
    tolerance_of,
)
from ..core.yaml_file import read_yaml
from ..launch import ConfigError, bundled_config, load_config

EXTRA = "pip install 'microdubins_ros[campaign]'"
JOURNAL = "rows.jsonl"
STATE = "campaign.json"


class TrialsError(Exception):
    """One line for the user, and the exit code."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("campaign", help="the campaign YAML (docs/campaigns.md), or a bundled one's name "
                                         "(campaign_rig, campaign_sweep)")
    parser.add_argument("-o", "--output", help="results folder (default: out/trials_<campaign file name>)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, help="local worker processes (default: the CPU count)")
    where.add_argument("--scheduler", help="a Dask scheduler's address, tcp://HOST:8786 (dask[distributed])")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--plot", action="store_true", help="success rate and error quantiles per swept parameter")
    parser.add_argument("--resume", action="store_true", help="continue the campaign in RESULTS_DIR")


def _need(module: str, why: str) -> None:
    if importlib.util.find_spec(module) is None:
        raise TrialsError(f"{why} needs {module}, which is not installed: {EXTRA}")


def campaign_path(name: str) -> Path:
    """``name`` as a path, else a bundled campaign of that name (``campaign_rig``, ``campaign_rig.yaml``:
    shipped beside the launch configs), so that an installed package's campaigns can be named."""
    path = Path(name)
    if path.is_file() or "/" in name:
        return path
    for candidate in (name, f"{name}.yaml"):
        try:
            return bundled_config(candidate)
        except ConfigError:
            continue
    return path


def load_campaign(path: str) -> Campaign:
    """The campaign of ``path`` (or a bundled campaign's name) on its base config (a bundled name
    or a path, relative to the file)."""
    path = str(campaign_path(path))
    data = read_yaml(Path(path), "campaign", CampaignError)
    if not isinstance(data, dict) or "base" not in data:
        raise CampaignError(f"{path}: a campaign needs 'base:' (a stack config: a bundled name or a path)")
    base = data["base"]
    if not isinstance(base, str) or not base:
        raise CampaignError(f"{path}: base must be a config name or path, got {base!r}")
    near = Path(path).parent / base
    try:
        config = load_config(str(near) if near.is_file() else base)
    except ConfigError as exc:
        raise CampaignError(f"{path}: base: {exc}") from None
    blocks = {k: dict((v or {}).get("ros__parameters", {}) or {}) for k, v in config.params.items()}
    tracker = any(n.name == "tracker_bridge" for n in config.enabled)
    detector = any(n.name == "camera_detector" for n in config.enabled)
    return read_campaign(data, blocks, tracker, Path(path).stem, base, detector)


def _job(spec: TrialSpec) -> dict[str, Any]:
    """A worker's trial (one BLAS thread: the runner's matrices are tiny; workers are the parallelism)."""
    single_blas_thread()
    return run_trial(spec)


def _read_journal(path: Path) -> dict[tuple[int, int, int], dict[str, Any]]:
    rows: dict[tuple[int, int, int], dict[str, Any]] = {}
    if not path.is_file():
        return rows
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
            rows[(int(row["point"]), int(row["seed"]), int(row["trial"]))] = row
        except (ValueError, KeyError, TypeError):
            continue  # a line cut short by a kill
    return rows


def _prepare(out: Path, camp: Campaign, resume: bool) -> dict[tuple[int, int, int], dict[str, Any]]:
    """The results folder made and checked; the rows already finished there (``--resume``)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise TrialsError(f"results folder {out} cannot be written: {exc.strerror or exc}") from None
    state = out / STATE
    done = _read_journal(out / JOURNAL)
    if resume:
        if state.is_file():
            try:
                digest = json.loads(state.read_text()).get("digest")
            except ValueError:
                digest = None
            if digest != camp.digest():
                raise TrialsError(f"{out} holds another campaign's results (or this file changed): "
                                  "not resumed; use another -o")
    elif done or state.is_file():
        raise TrialsError(f"{out} already holds results: --resume to continue them, or another -o")
    _write(state, json.dumps({"name": camp.name, "digest": camp.digest(), "trials": len(camp.specs),
                              "swept": camp.swept, "points": camp.points}, default=str, indent=1))
    return done


def _write(path: Path, text: str) -> None:
    try:
        path.write_text(text)
    except OSError as exc:
        raise TrialsError(f"cannot write {path}: {exc.strerror or exc}") from None


def _local(specs: list[TrialSpec], workers: int) -> Iterator[dict[str, Any]]:
    if workers <= 1:
        single_blas_thread()
        for s in specs:
            yield run_trial(s)
        return
    ctx = multiprocessing.get_context("spawn")  # no fork of a process with threads (tqdm's)
    pool = cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_ignore_sigint)
    finished = False
    try:
        futures = [pool.submit(_job, s) for s in specs]
        for f in cf.as_completed(futures):
            yield f.result()
        finished = True
    finally:  # (Ctrl-C, or the consumer stopped): the trials still running are abandoned
        procs = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=finished, cancel_futures=True)
        if not finished:
            for proc in procs:
                if proc.is_alive():
                    proc.terminate()
            for proc in procs:
                proc.join(5)


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the command (which keeps the finished rows and stops them)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _dask(specs: list[TrialSpec], address: str) -> Iterator[dict[str, Any]]:
    _need("distributed", "--scheduler")
    import logging

    from distributed import Client, as_completed
    quiet = logging.getLogger("distributed")  # its reconnection tracebacks: the one line below says it
    quiet.setLevel(logging.CRITICAL)
    for handler in quiet.handlers:
        handler.setLevel(logging.CRITICAL)
    try:
        client = Client(address, timeout="5s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise TrialsError(f"Dask scheduler {address} cannot be reached: {str(exc).splitlines()[0]}") from None
    try:
        futures = client.map(_job, specs, pure=False)
        try:
            for f in as_completed(futures):
                yield f.result()
        except (OSError, TimeoutError) as exc:
            raise TrialsError(f"lost the Dask scheduler {address} mid-run: {str(exc).splitlines()[0]}", 1) from None
        except Exception as exc:  # a worker's error, or the cluster going away (CancelledError, CommClosedError)
            if type(exc).__name__ in ("CancelledError", "CommClosedError", "FutureCancelledError"):
                raise TrialsError(f"lost the Dask scheduler {address} mid-run ({type(exc).__name__})", 1) from None
            raise
    finally:
        try:
            client.close(timeout=5)
        except Exception:  # (a scheduler already gone)
            pass


def _tables(out: Path, camp: Campaign, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """results.parquet, results.csv and summary.md from ``rows`` (sorted by point, seed, trial)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    rows = sorted(rows, key=lambda r: (r["point"], r["seed"], r["trial"]))
    cols = ["point", *camp.swept, *COLUMNS[1:]]
    table = {c: [r.get(c) for r in rows] for c in cols}
    try:
        pq.write_table(pa.table(table), out / "results.parquet")
        with open(out / "results.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    except OSError as exc:
        raise TrialsError(f"cannot write the results in {out}: {exc.strerror or exc}") from None
    first: dict[int, TrialSpec] = {}
    for s in camp.specs:
        first.setdefault(s.point, s)
    tol = {k: tolerance_of(s) for k, s in first.items()}
    summ = summary(rows, camp.points, lambda k: tol[k])
    _write(out / "summary.md", summary_table(summ, camp.swept) + "\n")
    return summ


#: At most this many lines per panel: one per combination of the other swept parameters' values.
MAX_SERIES = 8


def _series(summ: list[dict[str, Any]], others: list[str]) -> dict[str, list[dict[str, Any]]]:
    """The sweep points grouped by the other swept parameters' values (label -> points), or all
    in one group when there are none or more than ``MAX_SERIES`` combinations."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for point in summ:
        label = ", ".join(f"{k} = {point.get(k)}" for k in others)
        groups.setdefault(label, []).append(point)
    return groups if len(groups) <= MAX_SERIES else {"all points (mean)": summ}


def _plots(out: Path, camp: Campaign, summ: list[dict[str, Any]]) -> list[str]:
    """One PNG per swept parameter: the share within tolerance and the median and p95 error
    against it, one line per combination of the other swept parameters (so that one parameter's
    effect is not averaged with another's)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    for name in camp.swept or ["point"]:
        others = [k for k in camp.swept if k != name]
        fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
        for k, (label, points) in enumerate(_series(summ, others).items()):
            values = sorted({s.get(name, s["point"]) for s in points}, key=lambda v: (str(type(v)), v))
            by = {v: [s for s in points if s.get(name, s["point"]) == v] for v in values}

            def mean(v: Any, key: str, by: dict[Any, list[dict[str, Any]]] = by) -> float:
                w = [s["trials"] for s in by[v]]
                return sum(s[key] * n for s, n in zip(by[v], w, strict=True)) / max(1, sum(w))
            x = list(range(len(values))) if any(isinstance(v, str) for v in values) else values
            color = f"C{k % 10}"
            a.plot(x, [100 * mean(v, "within_tolerance") for v in values], "o-", color=color, label=label or None)
            b.plot(x, [mean(v, "error_R_median") for v in values], "o-", color=color)
            b.plot(x, [mean(v, "error_R_p95") for v in values], "s--", color=color, alpha=0.7)
        a.set_xlabel(name)
        a.set_ylabel("within tolerance [%]")
        a.set_ylim(0, 105)
        if others:
            a.legend(fontsize=8)
        b.set_xlabel(name)
        b.set_ylabel("true final error / R (o median, s p95)")
        b.set_yscale("log")
        fig.suptitle(f"{camp.name}: {sum(s['trials'] for s in summ)} trials")
        fig.tight_layout()
        path = out / f"plot_{name.replace('.', '_')}.png"
        try:
            fig.savefig(path, dpi=90)
        except OSError as exc:
            raise TrialsError(f"cannot write {path}: {exc.strerror or exc}") from None
        finally:
            plt.close(fig)
        paths.append(str(path))
    return paths


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except TrialsError as exc:
        print(f"microdubins trials: error: {exc}", file=sys.stderr)
        return exc.code
    except CampaignError as exc:
        print(f"microdubins trials: error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    _need("pyarrow", "microdubins trials")
    _need("tqdm", "microdubins trials")
    if args.workers is not None and args.workers < 1:
        raise TrialsError(f"--workers must be >= 1, got {args.workers}")
    camp = load_campaign(args.campaign)
    out = Path(args.output or Path("out") / f"trials_{Path(args.campaign).stem}")
    done = _prepare(out, camp, args.resume)
    todo = [s for s in camp.specs if s.key not in done]
    rows = [done[s.key] for s in camp.specs if s.key in done]
    from tqdm import tqdm
    bar = tqdm(total=len(camp.specs), initial=len(rows), unit="trial", file=sys.stderr, dynamic_ncols=True,
               disable=None, desc=camp.name)
    workers = args.workers or os.cpu_count() or 1
    source = _dask(todo, args.scheduler) if args.scheduler else _local(todo, workers)
    code = 0
    try:
        with open(out / JOURNAL, "a") as journal:
            for row in source:
                journal.write(json.dumps(row, default=_plain) + "\n")
                journal.flush()
                rows.append(row)
                bar.update(1)
    except KeyboardInterrupt:
        code = 130
    except TrialsError as exc:
        if exc.code != 1:
            raise
        print(f"microdubins trials: error: {exc}; {len(rows)} finished rows kept in {out}", file=sys.stderr)
        code = 1
    except OSError as exc:
        raise TrialsError(f"cannot write {out / JOURNAL}: {exc.strerror or exc}") from None
    finally:
        bar.close()
        if hasattr(source, "close"):
            source.close()
    summ = _tables(out, camp, rows) if rows else []
    plots = _plots(out, camp, summ) if args.plot and summ else []
    if code == 130:
        print(f"microdubins trials: interrupted: {len(rows)} of {len(camp.specs)} trials done and kept in {out}; "
              "--resume continues", file=sys.stderr)
    if args.json:
        print(json.dumps({"campaign": camp.name, "results": str(out), "trials": len(camp.specs),
                          "finished": len(rows), "summary": summ, "plots": plots}, default=_plain))
    elif summ:
        print(summary_table(summ, camp.swept))
        print(f"\n{len(rows)} of {len(camp.specs)} trials; results: {out}/results.parquet, results.csv"
              + (f"; plots: {', '.join(plots)}" if plots else ""))
    return code


def _plain(v: Any) -> Any:
    """JSON for numpy scalars; NaN stays NaN (json writes it)."""
    if hasattr(v, "item"):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return v
    return str(v)
