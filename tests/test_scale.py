"""Evaluate in partitions of whole flights, in-process and on Dask, with identical results.

The cluster tests start a ``LocalCluster`` of 2 worker processes x 1 thread. ``res-rlstm`` is the
default learned model, trained on first use into the cache (``RLSTM_CACHE``) like ``evaluate`` does.
"""
import json
import os
import signal
import threading
import time

import pandas as pd
import pytest

from rlstm_utils import cli
from rlstm_utils.core.config import EvalConfig
from rlstm_utils.data import simulate
from rlstm_utils.scale import evaluate_partitioned, inputs, read_predictions
from rlstm_utils.studies import default_model as shipped_model
from rlstm_utils.studies import user_data

MODELS = ("cv", "kf", "res-rlstm")


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    root = tmp_path_factory.mktemp("scale")
    df = simulate.simulate(n_trajectories=12, seed=5)
    df.to_csv(root / "sim.csv", index=False)
    return dict(root=root, df=df, csv=root / "sim.csv")


@pytest.fixture(scope="module")
def default_model():
    return shipped_model.load_default("next")     # once per cache, as evaluate's first use would


@pytest.fixture
def local_client():
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"RLSTM_THREADS": "1"}) as cluster, Client(cluster) as client:
        yield client


def exact_csv(path) -> pd.DataFrame:
    return pd.read_csv(path, dtype={"traj_id": str}, float_precision="round_trip")


def split_files(df: pd.DataFrame, folder, spread: str, second: str = "b.parquet") -> None:
    """The flights over two files (``a.csv`` and ``second``); flight ``spread`` has rows in both."""
    folder.mkdir()
    ids = sorted(df.flight_id.unique())
    a = df[df.flight_id.isin(ids[::2])]
    b = df[~df.flight_id.isin(ids[::2])]
    g = df[df.flight_id == spread]
    half = g.index[: len(g) // 2]
    a = pd.concat([a.drop(index=g.index, errors="ignore"), g.loc[half]])
    b = pd.concat([g.drop(index=half), b.drop(index=g.index, errors="ignore")])
    a.to_csv(folder / "a.csv", index=False)
    if second.endswith(".parquet"):
        b.to_parquet(folder / second, index=False)
    else:
        b.to_csv(folder / second, index=False)


# -- input: files, folders, globs, Parquet, partitions of whole flights ------------------------------

def test_partitions_hold_whole_flights_across_files(sim, tmp_path):
    df = sim["df"]
    spread = sorted(df.flight_id.unique())[1]
    split_files(df, tmp_path / "arch", spread)
    files = inputs.discover(tmp_path / "arch")
    assert [f.name for f in files] == ["a.csv", "b.parquet"]
    assert inputs.discover(str(tmp_path / "arch" / "*.parquet")) == [tmp_path / "arch" / "b.parquet"]
    indexes = [inputs.index_file(f) for f in files]
    parts = inputs.plan(indexes, 5)
    flights = [f for p in parts for f in p.flights]
    assert sorted(flights) == sorted(df.flight_id.unique()) and len(flights) == len(set(flights))
    holder = next(p for p in parts if spread in p.flights)
    assert len(holder.files) == 2
    got = inputs.load_partition(holder)
    for f in holder.flights:                       # every row of each flight, in its own order
        want = df[df.flight_id == f]               # (a CSV parses to within 1 ulp of what was written)
        pd.testing.assert_series_equal(got[got.flight_id == f].t.reset_index(drop=True),
                                       want.t.reset_index(drop=True), check_exact=False, rtol=1e-15)


def test_parquet_reads_like_csv_with_the_column_mapping(tmp_path):
    df = simulate.simulate(n_trajectories=2, seed=1)[["flight_id", "t", "lat", "lon", "alt"]]
    opensky = df.rename(columns={"flight_id": "icao24", "lat": "latitude", "lon": "longitude", "alt": "baroaltitude"})
    opensky = opensky.assign(time=pd.Timestamp("2024-05-01", tz="UTC") + pd.to_timedelta(opensky.pop("t"), "s"))
    opensky.to_csv(tmp_path / "s.csv", index=False)
    opensky.to_parquet(tmp_path / "s.parquet", index=False)
    cols = {"icao24": "flight_id", "time": "t", "latitude": "lat", "longitude": "lon", "baroaltitude": "alt"}
    a = inputs.read_file(tmp_path / "s.csv", cols, "datetime").drop(columns="source")
    b = inputs.read_file(tmp_path / "s.parquet", cols, "datetime").drop(columns="source")
    pd.testing.assert_frame_equal(a, b, check_exact=False, rtol=1e-15)   # pandas' CSV parser: within 1 ulp
    # one time origin for the whole archive: a flight split over two files keeps its clock
    half = len(opensky) // 2
    opensky.iloc[:half].to_parquet(tmp_path / "p1.parquet", index=False)
    opensky.iloc[half:].to_parquet(tmp_path / "p2.parquet", index=False)
    ix = [inputs.index_file(tmp_path / f"p{k}.parquet", cols, "datetime") for k in (1, 2)]
    part = inputs.plan(ix, 10)[0]
    c = inputs.load_partition(part, cols, "datetime", origin=inputs.time_origin(ix))
    pd.testing.assert_series_equal(c.t, b.t, check_exact=True)


def test_a_bad_cell_in_a_parquet_file_names_file_column_and_row(tmp_path):
    df = simulate.simulate(n_trajectories=1, seed=1)[["traj_id", "t", "lat", "lon", "alt"]]
    df["lat"] = df.lat.astype(str)                 # a text column, as exports of mixed sources have
    df.loc[3, "lat"] = "north"
    df.to_parquet(tmp_path / "bad.parquet", index=False)
    with pytest.raises(Exception, match=r"non-numeric value 'north' \(file .*bad.parquet, column 'lat', row 3\)"):
        inputs.read_parquet(tmp_path / "bad.parquet")


# -- identical results in-process, on a cluster, with any partition size ---------------------------

@pytest.mark.slow
def test_identical_results_in_process_on_a_cluster_and_any_partition_size(sim, default_model, local_client, tmp_path):
    cfg = EvalConfig(models=MODELS, online_iters=3)
    base = user_data.evaluate_file(sim["csv"], tmp_path / "base", cfg)       # today's in-process path
    want = exact_csv(tmp_path / "base" / "predictions.csv")
    want_log = pd.read_csv(tmp_path / "base" / "cleaning_log.csv")
    spread = sorted(sim["df"].flight_id.unique())[3]
    split_files(sim["df"], tmp_path / "arch", spread, "b.csv")   # CSV: parses exactly like sim.csv
    runs = {"in-process, 5 flights": dict(data=sim["csv"], partition_flights=5),
            "cluster, 2 flights": dict(data=sim["csv"], partition_flights=2, client=local_client, scheduler="local"),
            "cluster, folder of 2 CSV, 4": dict(data=tmp_path / "arch", partition_flights=4,
                                                      client=local_client, scheduler="local")}
    for k, (name, kw) in enumerate(runs.items()):
        out = tmp_path / f"run{k}"
        summary, record = evaluate_partitioned(kw.pop("data"), out, cfg, progress=False, **kw)
        pd.testing.assert_frame_equal(read_predictions(out), want, check_exact=True, obj=name)
        pd.testing.assert_frame_equal(summary.reset_index(drop=True), base.reset_index(drop=True), check_exact=True)
        pd.testing.assert_frame_equal(pd.read_csv(out / "summary.csv"), pd.read_csv(tmp_path / "base" / "summary.csv"),
                                      check_exact=True)
        log = pd.read_csv(out / "cleaning_log.csv")
        assert sorted(map(tuple, log.astype(str).to_numpy())) == sorted(map(tuple, want_log.astype(str).to_numpy()))
        run = json.loads((out / "run.json").read_text())
        assert run["outcome"] == "ok" and run["scale"]["partitions"] == len(list((out / "predictions").iterdir()))
        assert run["scale"]["cost"]["flights"] == sim["df"].flight_id.nunique()


def test_the_summary_merges_exact_partition_sums_to_the_in_process_bytes(sim, tmp_path):
    """summary.csv from per-partition sums: the same bytes for 1- and 5-flight partitions (with and
    without prediction rows) as the in-process run, and partials merged in any order and any split of
    the rows give the in-process summary; each mean is within 4 ulp of numpy's pairwise mean."""
    import numpy as np

    from rlstm_utils.studies import mergeable

    cfg = EvalConfig(models=("cv", "kf"))
    base = user_data.evaluate_file(sim["csv"], tmp_path / "base", cfg)
    want = (tmp_path / "base" / "summary.csv").read_bytes()
    for n, rows in ((1, True), (5, False)):
        out = tmp_path / f"p{n}"
        summary, record = evaluate_partitioned(sim["csv"], out, cfg, progress=False, partition_flights=n,
                                               predictions=rows)
        assert record["scale"]["partitions"] == -(-sim["df"].flight_id.nunique() // n)
        pd.testing.assert_frame_equal(summary.reset_index(drop=True), base.reset_index(drop=True), check_exact=True)
        assert (out / "summary.csv").read_bytes() == want
        assert (out / "predictions").is_dir() == rows
        assert record["n_predictions"] == len(read_predictions(tmp_path / "p1"))
    pred = exact_csv(tmp_path / "base" / "predictions.csv")
    shuffled = pred.sample(frac=1.0, random_state=3)
    partials = [mergeable.partial(shuffled.iloc[k::7]) for k in range(7)]
    merged = mergeable.finish(mergeable.merge(reversed(partials)))
    pd.testing.assert_frame_equal(merged, user_data.summarise(pred), check_exact=True)
    pd.testing.assert_frame_equal(merged.reset_index(drop=True),
                                  base.drop(columns="formulation").reset_index(drop=True), check_exact=True)
    numpy_mean = pred.groupby("model").j3d_geodesic_m.mean().reindex(merged.model).to_numpy()
    assert np.all(np.abs(merged.j3d_geodesic_m.to_numpy() - numpy_mean) <= 4 * np.spacing(numpy_mean))


def tiny_checkpoint(root, df):
    """An untrained 2-copy paper checkpoint: RLSTM's online loop makes a task slow enough to kill."""
    from rlstm_utils.data import normalise
    from rlstm_utils.learning import checkpoints, models
    from rlstm_utils.predictors import baselines, kinematics

    frame = normalise.ZScore.fit(df)
    frame.save(root / "scaler.json")
    checkpoints.save(models.build("lstm", 2, seeds=[1, 2]), root / "models" / "lstm", seeds=[1, 2], scaler=frame)
    baselines.save({"cv": kinematics.ConstantVelocity()}, root / "models" / "physics.json", 2)
    return root


def _kill_a_busy_worker(client, run_dir, source, cfg):
    """Run the evaluation on the cluster and SIGKILL the first worker seen holding a partition.

    Returns the killed partitions' keys, the scheduler's story of them, the scheduler's time of the
    worker's removal and any error of the run."""
    pids = client.run(os.getpid)
    done, errors = threading.Event(), []

    def run():
        try:
            evaluate_partitioned(source, run_dir, cfg, partition_flights=2, progress=False,
                                 client=client, scheduler="local")
        except BaseException as exc:   # noqa: BLE001  (reported by the caller's assertion)
            errors.append(exc)
        finally:
            done.set()

    thread = threading.Thread(target=run)
    thread.start()
    victim, deadline = None, time.time() + 60
    while victim is None and time.time() < deadline and not done.is_set():
        busy = {w: ks for w, ks in client.processing().items()
                if any(str(k).startswith("rlstm-partition-") for k in ks)}
        victim = next(iter(busy), None)
        time.sleep(0.05)
    assert victim is not None, "no partition ran on a worker"
    lost = [k for k in busy[victim] if str(k).startswith("rlstm-partition-")]
    os.kill(pids[victim], signal.SIGKILL)           # mid-run: that worker holds a partition
    thread.join(120)
    assert victim not in client.nthreads()          # that worker is gone (its nanny started another)

    def scheduler_side(dask_scheduler):
        removed = [t for t, e in dask_scheduler.get_events("all")
                   if isinstance(e, dict) and e.get("action") == "remove-worker" and e.get("worker") == victim]
        return [(s[0], s[2], s[-1]) for s in dask_scheduler.story(*lost)], min(removed, default=None)

    story, removed_at = client.run_on_scheduler(scheduler_side)
    return lost, story, removed_at, errors


@pytest.mark.heavy
@pytest.mark.slow
def test_a_killed_worker_has_its_partition_recomputed(sim, local_client, tmp_path):
    df = simulate.simulate(n_trajectories=6, seed=7)
    df.to_csv(tmp_path / "sim6.csv", index=False)
    cfg = EvalConfig(models=("cv", "rlstm"), checkpoint=tiny_checkpoint(tmp_path, df), online_iters=300)
    evaluate_partitioned(tmp_path / "sim6.csv", tmp_path / "ref", cfg, partition_flights=2, progress=False)
    for attempt in range(3):     # a kill can land after the partition's result reached the scheduler: kill again
        run_dir = tmp_path / f"killed-{attempt}"
        lost, story, removed_at, errors = _kill_a_busy_worker(local_client, run_dir, tmp_path / "sim6.csv", cfg)
        assert not errors, errors
        assert removed_at is not None, "the scheduler has no record of removing the killed worker"
        pd.testing.assert_frame_equal(read_predictions(run_dir), read_predictions(tmp_path / "ref"),
                                      check_exact=True)
        recomputed = [k for k in lost if sum(key == k and finish == "processing" for key, finish, _ in story) >= 2]
        finished = [k for k in lost if any(key == k and finish == "memory" and at < removed_at
                                           for key, finish, at in story)]
        assert set(recomputed) | set(finished) == set(lost), story   # none lost without being recomputed
        if recomputed:
            return
    pytest.fail("in 3 runs every killed worker had finished its partition before the scheduler removed it")


# -- what the client keeps ----------------------------------------------------------------------------

def test_the_cleaning_logs_keep_an_empty_log_once_and_concatenate_as_all_of_them(sim):
    """Partitions' logs with rows, without rows and with split rows only (no position): the kept tables give
    the concatenation of every partition's log, column types included (dropping every empty log would not:
    ``rows`` would be integers)."""
    from rlstm_utils.data import cleaning
    from rlstm_utils.scale import task
    from rlstm_utils.scale.run import CleaningLogs

    raw = sim["df"]
    first = raw[raw.flight_id == raw.flight_id.iloc[0]]
    spiky = first.copy()
    spiky.loc[spiky.index[5], "lat"] += 0.5                   # one far report: a dropped row with a position
    tables = [task.sort_log(cleaning.clean(df, cleaning.CleaningConfig(min_points=n))[1].table)
              for df, n in ((first, 18), (spiky, 18), (first, 10_000), (first, 18), (spiky.iloc[:10], 18))]
    assert [len(t) > 0 for t in tables] == [False, True, True, False, True]
    logs = CleaningLogs()
    for k, t in reversed(list(enumerate(tables))):
        logs.add(k, t)
    want = task.sort_log(pd.concat(tables, ignore_index=True))
    pd.testing.assert_frame_equal(task.sort_log(logs.table()), want, check_exact=True)
    assert len(logs.empty) == 1 and sorted(logs.tables) == [1, 2, 4]
    assert task.sort_log(pd.concat([t for t in tables if len(t)], ignore_index=True)).rows.dtype != want.rows.dtype


def test_a_cluster_run_has_a_bounded_number_of_partitions_submitted(sim, tmp_path, monkeypatch):
    """The client submits partitions as results come back (at most ``run.ahead`` at once), not all at the
    start: the scheduler's tasks do not grow with the archive; the summary is the in-process one."""
    from dask.distributed import Client, LocalCluster

    from rlstm_utils.scale import run

    monkeypatch.setattr(run, "MIN_AHEAD", 3)
    monkeypatch.setattr(run, "AHEAD_PER_WORKER", 1)
    submit, live = run.submit_partitions, []

    def counted(client, parts, *args, **kw):
        futures = submit(client, parts, *args, **kw)
        live.append(sum(str(key).startswith("rlstm-partition") for key in client.futures))
        return futures

    monkeypatch.setattr(run, "submit_partitions", counted)
    cfg = EvalConfig(models=("cv",))
    user_data.evaluate_file(sim["csv"], tmp_path / "base", cfg)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        _, record = evaluate_partitioned(sim["csv"], tmp_path / "out", cfg, progress=False, partition_flights=1,
                                         client=client, scheduler="local", predictions=False)
    assert record["scale"]["partitions"] == sim["df"].flight_id.nunique() == 12
    assert max(live) == 3 and len(live) > 3, live
    assert (tmp_path / "out" / "summary.csv").read_bytes() == (tmp_path / "base" / "summary.csv").read_bytes()


# -- the command line --------------------------------------------------------------------------------

def test_partitioned_run_from_the_command_line(sim, default_model, tmp_path, capsys):
    out = tmp_path / "o"
    (tmp_path / "o").mkdir()
    (out / "predictions.csv").write_text("stale\n")
    argv = ["evaluate", "--data", sim["csv"], "--out", out, "--models", "cv,kf", "--partition-flights", 5]
    assert cli.main([str(a) for a in argv]) == 2                      # earlier results: refused
    assert "holds earlier results" in capsys.readouterr().err
    assert cli.main([str(a) for a in argv + ["--overwrite"]]) == 0
    printed = capsys.readouterr().out
    assert "model-iterations" in printed and "flights like these in 1 h" in printed
    assert sorted(p.name for p in out.iterdir()) == ["cleaning_log.csv", "predictions", "run.json", "summary.csv"]
    assert len(list((out / "predictions").glob("part-*.parquet"))) == 3
    run = json.loads((out / "run.json").read_text())
    assert run["scale"]["scheduler"] is None and run["scale"]["workers"] == 1
    assert {"model_iterations_per_s", "worker_s_per_flight", "wall_s"} <= set(run["scale"]["cost"])
    assert [r["flights"] for r in run["scale"]["estimate"]] == [1_000, 10_000, 100_000]
    bare = tmp_path / "bare"                                          # a single file: partitioned, no rows
    assert cli.main([str(a) for a in ["evaluate", "--data", sim["csv"], "--out", bare, "--models", "cv,kf",
                                      "--no-predictions"]]) == 0
    assert "part-*.parquet" not in capsys.readouterr().out
    assert sorted(p.name for p in bare.iterdir()) == ["cleaning_log.csv", "run.json", "summary.csv"]
    assert (bare / "summary.csv").read_bytes() == (out / "summary.csv").read_bytes()


@pytest.mark.parametrize("extra, message", [
    (["--scheduler", "nowhere"], "--scheduler must be local or an address"),
    (["--workers", "2"], "--workers sizes a --scheduler local cluster"),
    (["--partition-flights", "0"], "--partition-flights must be an integer >= 1"),
    (["--scheduler", "local", "--workers", "0"], "--workers must be an integer >= 1"),
])
def test_bad_scale_options_are_one_line(sim, tmp_path, capsys, extra, message):
    rc = cli.main(["evaluate", "--data", str(sim["csv"]), "--out", str(tmp_path / "o"), "--models", "cv"] + extra)
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_a_folder_without_csv_or_parquet_is_a_data_error(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("x")
    assert cli.main(["evaluate", "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "holds no CSV or Parquet file" in capsys.readouterr().err
