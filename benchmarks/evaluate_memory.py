"""The client's own memory of ``evaluate --scheduler local`` on archives of growing size.

Makes archives of simulated flights as many Parquet files of about ``--file-reports`` reports each (a pool of
``--distinct`` files, each its own ``simulate.simulate`` call and seed, repeated under new flight ids: no
archive sits in memory at once), then runs the real command on each::

    python -m rlstm_utils evaluate --data ARCHIVE --out OUT --models cv --scheduler local --workers 2

as a subprocess and measures the **client process's own** peak resident set (``getrusage(RUSAGE_SELF)`` of the
client, written at its exit; the LocalCluster's scheduler and nannies live in that process, its workers do not)
and, sampled every ``--interval`` s from ``/proc``, the client's resident set and high-water mark and those of its
worker processes (for context; the ``_mb`` columns are MiB). Writes ``evaluate_memory.csv`` and
``evaluate_memory.json`` (provenance, the client's sampled resident set over time) into ``--out``.

    PYTHONPATH=. python benchmarks/evaluate_memory.py --sizes 1e6,1e7 [--scratch /tmp/memarch] [--no-predictions]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
MEAN_REPORTS = 73.0          # simulate's mean broadcast points per flight (points drawn in [26, 121))
COLUMNS = ["traj_id", "flight_id", "t", "lat", "lon", "alt"]

# the client: `python -m rlstm_utils ...` run through runpy, its own ru_maxrss written at exit
CLIENT = """
import atexit, os, resource, runpy, sys
def _peak():
    with open(os.environ["RLSTM_PEAK_FILE"], "w") as f:
        f.write(str(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss))
atexit.register(_peak)
sys.argv = ["rlstm_utils"] + sys.argv[1:]
runpy.run_module("rlstm_utils", run_name="__main__", alter_sys=True)
"""


def make_pool_file(path: Path, number: int, flights: int, seed0: int) -> int:
    """One simulated file of the pool: ``flights`` flights from seed ``seed0 + number``, tidy columns only."""
    from rlstm_utils.data import simulate

    if not path.exists():
        tmp = path.with_suffix(".tmp")
        simulate.simulate(n_trajectories=flights, seed=seed0 + number)[COLUMNS].to_parquet(tmp, index=False)
        os.replace(tmp, path)
    return pq_rows(path)


def pq_rows(path: Path) -> int:
    import pyarrow.parquet as pq

    return pq.ParquetFile(path).metadata.num_rows


def make_archive(scratch: Path, reports: int, file_reports: int, distinct: int, seed0: int,
                 jobs: int) -> tuple[Path, int, int]:
    """A folder of Parquet files holding at least ``reports`` reports. File ``k`` holds the flights of pool file
    ``k % distinct`` (simulated once, seed ``seed0 + k % distinct``) under ids of its own (``kNNNNN-sim-III``),
    so every flight of the archive is a flight of its own to ``evaluate``. Returns (folder, files, reports)."""
    pool = scratch / "pool"
    pool.mkdir(parents=True, exist_ok=True)
    per_file = max(1, round(file_reports / MEAN_REPORTS))
    paths = [pool / f"sim-{k:05d}.parquet" for k in range(distinct)]
    with ProcessPoolExecutor(jobs) as ex:
        counts = list(ex.map(make_pool_file, paths, range(distinct), [per_file] * distinct, [seed0] * distinct))
    folder = scratch / f"archive-{reports}"
    done = folder / "complete.json"
    if done.exists():
        made = json.loads(done.read_text())
        if made["distinct"] == distinct and made["seed"] == seed0 and made["file_reports"] == file_reports:
            return folder, made["files"], made["reports"]
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    total, k = 0, 0
    while total < reports:
        df = pd.read_parquet(paths[k % distinct])
        ids = f"k{k:05d}-" + df.traj_id.astype(str)
        df.assign(traj_id=ids, flight_id=ids).to_parquet(folder / f"part-{k:05d}.parquet", index=False)
        total += counts[k % distinct]
        k += 1
    done.write_text(json.dumps(dict(distinct=distinct, seed=seed0, file_reports=file_reports, files=k,
                                    reports=total)))
    return folder, k, total


def _status(pid: int) -> dict:
    """VmRSS and VmHWM of ``pid`` in bytes (empty once it has gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return {k: int(v.split()[0]) * 1024 for k, v in (line.split(":", 1) for line in f)
                    if k in ("VmRSS", "VmHWM")}
    except (OSError, ValueError):
        return {}


def run_client(archive: Path, out: Path, args) -> dict:
    """The command as a subprocess, sampled every ``args.interval`` s."""
    import psutil

    cmd = [sys.executable, "-c", CLIENT, "evaluate", "--data", str(archive), "--out", str(out), "--models",
           args.models, "--scheduler", "local", "--workers", str(args.workers), "--overwrite"]
    if args.partition_flights:
        cmd += ["--partition-flights", str(args.partition_flights)]
    if args.no_predictions:
        cmd.append("--no-predictions")
    peak_file = Path(tempfile.mkstemp(prefix="client-peak-")[1])
    env = dict(os.environ, PYTHONPATH=str(ROOT), RLSTM_PEAK_FILE=str(peak_file))
    tic = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    me = psutil.Process(proc.pid)
    client_hwm, trace, workers, sum_peak = 0, [], {}, 0
    while proc.poll() is None:
        st = _status(proc.pid)
        if st:
            client_hwm = max(client_hwm, st.get("VmHWM", 0))
            trace.append((round(time.perf_counter() - tic, 1), st.get("VmRSS", 0)))
        try:
            kids = me.children(recursive=True)
        except psutil.Error:
            kids = []
        total = 0
        for k in kids:
            ks = _status(k.pid)
            if ks:
                workers[k.pid] = max(workers.get(k.pid, 0), ks.get("VmHWM", 0))
                total += ks.get("VmRSS", 0)
        sum_peak = max(sum_peak, total)
        time.sleep(args.interval)
    stdout, stderr = proc.communicate()
    wall = time.perf_counter() - tic
    if proc.returncode:
        raise SystemExit(f"evaluate failed ({proc.returncode}):\n{stderr[-3000:]}")
    peak = int(peak_file.read_text()) * 1024          # ru_maxrss: kilobytes on Linux
    peak_file.unlink()
    run = json.loads((out / "run.json").read_text())
    big = sorted(workers.values(), reverse=True)[:args.workers]     # the worker processes, not small helpers
    return dict(client_peak_mb=round(peak / 2**20, 1), client_hwm_sampled_mb=round(client_hwm / 2**20, 1),
                client_rss_last_mb=round(trace[-1][1] / 2**20, 1) if trace else None,
                workers_peak_max_mb=round(max(big) / 2**20, 1) if big else None,
                workers_rss_sum_peak_mb=round(sum_peak / 2**20, 1), wall_s=round(wall, 1),
                work_s=run["scale"]["cost"]["wall_s"], startup_s=run["scale"]["startup_s"],
                partitions=run["scale"]["partitions"], flights=run["scale"]["cost"]["flights"],
                reports_read=run["scale"]["cost"]["reports"], prediction_rows=run["n_predictions"],
                summary_sha256=hashlib.sha256((out / "summary.csv").read_bytes()).hexdigest()[:16],
                trace=trace, stdout_tail=stdout[-600:])


def main(argv=None) -> int:
    from rlstm_utils.core.provenance import code_version

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="1e6,1e7", help="archive sizes in reports, comma-separated")
    p.add_argument("--scratch", type=Path, default=Path("/tmp/memarch"), help="archives and outputs (outside the repo)")
    p.add_argument("--file-reports", type=int, default=50_000, help="about this many reports per Parquet file")
    p.add_argument("--distinct", type=int, default=20,
                   help="simulated files in the pool (each SEED + k); larger archives repeat them under new ids")
    p.add_argument("--seed", type=int, default=1000, help="pool file k is simulated with seed SEED + k")
    p.add_argument("--models", default="cv")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--partition-flights", type=int, default=None)
    p.add_argument("--no-predictions", action="store_true")
    p.add_argument("--jobs", type=int, default=2, help="processes simulating the files")
    p.add_argument("--interval", type=float, default=0.2, help="seconds between samples of /proc")
    p.add_argument("--out", type=Path, default=ROOT / "reports/results/scale")
    p.add_argument("--append", action="store_true", help="add rows to an existing evaluate_memory.csv")
    args = p.parse_args(argv)
    version = code_version()
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    args.out.mkdir(parents=True, exist_ok=True)
    csv, meta = args.out / "evaluate_memory.csv", args.out / "evaluate_memory.json"
    rows = pd.read_csv(csv).to_dict("records") if args.append and csv.exists() else []
    runs = json.loads(meta.read_text()).get("runs", []) if args.append and meta.exists() else []
    for size in sizes:
        tic = time.perf_counter()
        archive, n_files, reports = make_archive(args.scratch, size, args.file_reports, args.distinct, args.seed,
                                                  args.jobs)
        made = time.perf_counter() - tic
        print(f"{archive}: {n_files} files, {reports:,} reports ({made:.0f} s)", flush=True)
        res = run_client(archive, args.scratch / f"out-{size}", args)
        trace, tail = res.pop("trace"), res.pop("stdout_tail")
        row = dict(commit=version["commit"], dirty=version["dirty"], date=version["date"], machine=version["machine"],
                   models=args.models, workers=args.workers, predictions=not args.no_predictions,
                   size=size, files=n_files, reports=reports, **res)
        rows.append(row)
        step = max(1, len(trace) // 400)
        runs.append(dict(row, archive_s=round(made, 1), trace_s_mb=[(t, round(r / 2**20, 1)) for t, r in trace[::step]],
                         stdout_tail=tail))
        print(json.dumps(row), flush=True)
    table = pd.DataFrame(rows)
    for _, g in table.groupby(["commit", "models", "predictions"]):
        smallest = g.loc[g["size"].idxmin(), "client_peak_mb"]
        table.loc[g.index, "client_peak_ratio"] = (g.client_peak_mb / smallest).round(3)
    table.to_csv(csv, index=False)
    command = f"evaluate --models {args.models} --scheduler local --workers {args.workers}"
    meta.write_text(json.dumps(dict(**version, command=command,
                                    file_reports=args.file_reports, distinct=args.distinct, seed=args.seed,
                                    interval_s=args.interval,
                                    client_peak="getrusage(RUSAGE_SELF).ru_maxrss of the client process, at its exit",
                                    runs=runs), indent=1))
    print(table.drop(columns=["dirty", "machine"]).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
