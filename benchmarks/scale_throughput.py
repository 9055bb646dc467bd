"""``evaluate`` on a simulated archive: today's in-process path against rlstm_utils.scale in-process and on a
LocalCluster of 1 and 2 workers, wall time and model-iterations per second, and whether the predictions agree.

Two loads: the default models (``cv,kf,res-rlstm``; the cached res-rlstm is frozen when validation chose
k = 0, so it spends no model-iterations), and the paper's RLSTM retrained online (``cv,rlstm``,
``--online-iters``) on a tiny untrained 2-copy checkpoint made here, which measures model-iterations.

    RLSTM_CACHE=/tmp/cache PYTHONPATH=. python benchmarks/scale_throughput.py --flights 200 --partition-flights 25
"""
from __future__ import annotations

import argparse
import json
import logging
import tempfile
import time
from pathlib import Path

import pandas as pd


def tiny_checkpoint(root: Path, df: pd.DataFrame) -> Path:
    from rlstm_utils.data import normalise
    from rlstm_utils.learning import checkpoints, models
    from rlstm_utils.predictors import baselines, kinematics

    root.mkdir(parents=True, exist_ok=True)
    frame = normalise.ZScore.fit(df)
    frame.save(root / "scaler.json")
    checkpoints.save(models.build("lstm", 2, seeds=[1, 2]), root / "models" / "lstm", seeds=[1, 2], scaler=frame)
    baselines.save({"cv": kinematics.ConstantVelocity()}, root / "models" / "physics.json", 2)
    return root


def main(argv=None) -> int:
    from rlstm_utils import scale
    from rlstm_utils.core.config import EvalConfig
    from rlstm_utils.data import simulate
    from rlstm_utils.studies import user_data

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flights", type=int, default=200)
    p.add_argument("--partition-flights", type=int, default=25)
    p.add_argument("--online-iters", type=int, default=3)
    p.add_argument("--workers", default="1,2")
    p.add_argument("--skip-default", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    tmp = Path(tempfile.mkdtemp(prefix="scale-bench-"))
    df = simulate.simulate(n_trajectories=args.flights, seed=0)
    data = tmp / "sim.csv"
    df.to_csv(data, index=False)
    ck = tiny_checkpoint(tmp / "ck", df)
    loads = {"default (cv,kf,res-rlstm)": EvalConfig(models=("cv", "kf", "res-rlstm")),
             f"rlstm online k={args.online_iters} (cv,rlstm)": EvalConfig(models=("cv", "rlstm"), checkpoint=ck,
                                                                         online_iters=args.online_iters)}
    if args.skip_default:
        loads.pop(next(iter(loads)))
    rows = []
    for load, cfg in loads.items():
        tic = time.perf_counter()
        user_data.evaluate_file(data, tmp / "base", cfg, overwrite=True)
        rows.append(dict(load=load, run="today's in-process evaluate_file", wall_s=round(time.perf_counter() - tic, 2)))
        base = pd.read_csv(tmp / "base" / "predictions.csv", dtype={"traj_id": str}, float_precision="round_trip")
        runs = [("scale in-process", None, None)] + [(f"LocalCluster {w} worker(s)", "local", int(w))
                                                     for w in args.workers.split(",")]
        for name, scheduler, workers in runs:
            tic = time.perf_counter()
            _, record = scale.evaluate_partitioned(data, tmp / "out", cfg, overwrite=True, scheduler=scheduler,
                                                   workers=workers, partition_flights=args.partition_flights,
                                                   progress=False)
            c = record["scale"]["cost"]
            same = scale.read_predictions(tmp / "out").equals(base)
            rows.append(dict(load=load, run=name, wall_s=round(time.perf_counter() - tic, 2),
                             startup_s=record["scale"]["startup_s"], work_s=c["wall_s"],
                             worker_s=c["task_s"], model_iterations=c["model_iterations"],
                             iters_per_s=c["model_iterations_per_s"], identical=same))
            print(json.dumps(rows[-1]), flush=True)
    print(pd.DataFrame(rows).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
