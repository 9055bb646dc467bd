"""A sweep of ``online_iters`` on simulated flights: one ``evaluate`` per setting, against
:func:`rlstm_utils.scale.sweep.sweep` in-process and on a LocalCluster; wall times and whether every
setting's predictions are the same bits as ``evaluate`` alone. ``cv,rlstm`` on the tiny untrained
2-copy checkpoint of ``scale_throughput.py``.

    RLSTM_CACHE=/tmp/cache PYTHONPATH=. python benchmarks/sweep_throughput.py --flights 12 --iters 2,4
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import tempfile
import time
from pathlib import Path

import pandas as pd
from scale_throughput import tiny_checkpoint


def main(argv=None) -> int:
    from rlstm_utils.core.config import EvalConfig
    from rlstm_utils.data import simulate
    from rlstm_utils.scale.sweep import read_sweep, sweep
    from rlstm_utils.studies import user_data

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flights", type=int, default=12)
    p.add_argument("--iters", default="2,4")
    p.add_argument("--partition-flights", type=int, default=3)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    tmp = Path(tempfile.mkdtemp(prefix="sweep-bench-"))
    df = simulate.simulate(n_trajectories=args.flights, seed=0)
    df.to_csv(tmp / "sim.csv", index=False)
    base = EvalConfig(models=("cv", "rlstm"), checkpoint=tiny_checkpoint(tmp / "ck", df))
    grid = {"online_iters": [int(k) for k in args.iters.split(",")]}
    rows, alone = [], []
    tic = time.perf_counter()
    for k, it in enumerate(grid["online_iters"]):
        user_data.evaluate_file(tmp / "sim.csv", tmp / f"alone{k}", dataclasses.replace(base, online_iters=it))
        alone.append(pd.read_csv(tmp / f"alone{k}" / "predictions.csv", dtype={"traj_id": str},
                                 float_precision="round_trip"))
    rows.append(dict(run="evaluate per setting, in-process", wall_s=round(time.perf_counter() - tic, 2)))
    for name, kw in [("sweep, in-process", {}), (f"sweep, LocalCluster {args.workers} workers",
                                                 dict(scheduler="local", workers=args.workers))]:
        out = tmp / name.split(",")[1].strip().replace(" ", "-")
        tic = time.perf_counter()
        sweep(tmp / "sim.csv", grid, base, out=out, partition_flights=args.partition_flights, progress=False, **kw)
        wall = time.perf_counter() - tic
        same = all(read_sweep(out, k).drop(columns=["setting", "online_iters"]).equals(a) for k, a in enumerate(alone))
        rec = json.loads((out / "run.json").read_text())
        rows.append(dict(run=name, wall_s=round(wall, 2), startup_s=rec["scale"]["startup_s"],
                         work_s=rec["scale"]["cost"]["wall_s"], tasks=rec["scale"]["tasks"], identical=same))
    print(pd.DataFrame(rows).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
