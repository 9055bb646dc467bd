"""Sweeps -- evaluate's protocol for a grid of settings on one scheduler.

Small on purpose: 3 simulated flights, the motion model ``cv`` and the paper's ``rlstm`` on a tiny
untrained 2-copy checkpoint (so ``online_iters`` changes the predictions and there are two repeats),
1-2 online iterations a step. The cluster test starts a ``LocalCluster`` of 2 workers x 1 thread.
"""
import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from rlstm_utils import cli
from rlstm_utils.core.config import EvalConfig
from rlstm_utils.core.errors import ConfigError
from rlstm_utils.data import normalise, simulate
from rlstm_utils.learning import checkpoints, models
from rlstm_utils.predictors import baselines, kinematics
from rlstm_utils.scale import task
from rlstm_utils.scale.sweep import expand, read_sweep, sweep
from rlstm_utils.studies import user_data

GRID = {"online_iters": [1, 2]}


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """3 flights of 40 reports in a CSV and a tiny checkpoint (as benchmarks/scale_throughput.py makes)."""
    root = tmp_path_factory.mktemp("sweep")
    df = simulate.simulate(n_trajectories=3, seed=3).groupby("traj_id").head(40)   # 23 steps each: fast
    df.to_csv(root / "sim.csv", index=False)
    ck = root / "ck"
    frame = normalise.ZScore.fit(df)
    ck.mkdir()
    frame.save(ck / "scaler.json")
    checkpoints.save(models.build("lstm", 2, seeds=[1, 2]), ck / "models" / "lstm", seeds=[1, 2], scaler=frame)
    baselines.save({"cv": kinematics.ConstantVelocity()}, ck / "models" / "physics.json", 2)
    return dict(root=root, csv=root / "sim.csv", base=EvalConfig(models=("cv", "rlstm"), checkpoint=ck))


@pytest.fixture(scope="module")
def in_process(sim):
    """The sweep in this process, 2-flight partitions: 2 settings x 2 partitions."""
    out = sim["root"] / "in-process"
    summary = sweep(sim["csv"], GRID, sim["base"], out=out, partition_flights=2, progress=False)
    return dict(out=out, summary=summary)


def exact_csv(path) -> pd.DataFrame:
    return pd.read_csv(path, dtype={"traj_id": str}, float_precision="round_trip")


# -- the grid -----------------------------------------------------------------------------------------

def test_the_grid_is_every_combination_in_order():
    got = expand({"online_iters": [5, 10], "models": ["cv,kf", ("cv",)], "formulation": ["next"]},
                 {"thin_every": 2})
    assert [v for v, _ in got] == [dict(online_iters=i, models=m, formulation="next")
                                   for i in (5, 10) for m in (("cv", "kf"), ("cv",))]
    assert all(cfg.thin_every == 2 for _, cfg in got)
    assert got[1][1] == EvalConfig(online_iters=5, models=("cv",), thin_every=2)


@pytest.mark.parametrize("grid, base, message", [
    ({"window": [15, 16]}, None, "unknown sweep setting 'window': the window and horizon are the checkpoint's"),
    ({"online_itres": [1]}, None, "unknown sweep setting 'online_itres': the sweepable settings are models"),
    ({"online_iters": [0, 5]}, None, "sweep setting 'online_iters' must be an integer >= 1, not 0"),
    ({"online_iters": ["50"]}, None, "sweep setting 'online_iters' must be an integer >= 1, not '50'"),
    ({"online_iters": 50}, None, "sweep setting 'online_iters': give a list of values, not 50"),
    ({"online_iters": []}, None, "sweep setting 'online_iters' has no values"),
    ({"online_iters": [5, 5]}, None, "sweep setting 'online_iters' lists 5 twice"),
    ({"formulation": ["next", "later"]}, None, "formulation must be next or at, not 'later'"),
    ({"models": ["cv,nope"]}, None, "unknown predictor 'nope'"),
    ({"time_unit": ["s", "ms"]}, None, "says how the files are read"),
    ({}, None, "grid must be a non-empty dict"),
    ({"online_iters": [5]}, {"iters": 5}, "unknown setting 'iters' in the sweep's base"),
])
def test_a_bad_grid_is_a_config_error_naming_the_setting(grid, base, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        expand(grid, base)


# -- identical results --------------------------------------------------------------------------------

def test_a_setting_of_a_sweep_is_evaluate_alone(sim, in_process, tmp_path):
    cfg = dataclasses.replace(sim["base"], online_iters=2)
    want_summary = user_data.evaluate_file(sim["csv"], tmp_path / "alone", cfg)
    want = exact_csv(tmp_path / "alone" / "predictions.csv")
    rows = read_sweep(in_process["out"], setting=1)
    assert (rows.setting == 1).all() and (rows.online_iters == 2).all()
    pd.testing.assert_frame_equal(rows.drop(columns=["setting", "online_iters"]), want, check_exact=True)
    other = read_sweep(in_process["out"], setting=0)
    assert not np.array_equal(other[other.model == "rlstm"].lat_hat, want[want.model == "rlstm"].lat_hat)
    # the summary: evaluate's summary.csv, then the spread across repeats
    summary = pd.read_csv(in_process["out"] / "sweep_summary.csv")
    mine = summary[summary.setting == 1].reset_index(drop=True)
    pd.testing.assert_frame_equal(mine.drop(columns=["setting", "online_iters", "n_repeats",
                                                     "j3d_geodesic_m_repeat_std"]),
                                  pd.read_csv(tmp_path / "alone" / "summary.csv"), check_exact=True)
    assert list(mine.model) == list(want_summary.model)
    spread = mine.set_index("model")
    per_repeat = want[want.model == "rlstm"].groupby("repeat").j3d_geodesic_m.mean()
    assert spread.loc["rlstm", "n_repeats"] == 2 and spread.loc["cv", "n_repeats"] == 1
    assert spread.loc["rlstm", "j3d_geodesic_m_repeat_std"] == pytest.approx(per_repeat.std(), rel=1e-12)
    assert np.isnan(spread.loc["cv", "j3d_geodesic_m_repeat_std"])


@pytest.mark.heavy
@pytest.mark.slow
def test_a_sweep_on_a_cluster_is_the_sweep_in_process(sim, in_process, tmp_path, monkeypatch):
    """Submitted two tasks at a time (the window of 4 per worker, narrowed), as results come back."""
    from dask.distributed import Client, LocalCluster

    from rlstm_utils.scale import run as scale_run

    monkeypatch.setattr(scale_run, "MIN_AHEAD", 1)
    monkeypatch.setattr(scale_run, "AHEAD_PER_WORKER", 1)
    events, submit, progress = [], scale_run.submit_partitions, scale_run._progress

    def results(iterable, *a, **k):
        for item in progress(iterable, *a, **k):
            events.append(-1)
            yield item

    monkeypatch.setattr(scale_run, "submit_partitions", lambda client, parts, *a, **k: events.extend([1] * len(parts))
                        or submit(client, parts, *a, **k))
    monkeypatch.setattr(scale_run, "_progress", results)

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"RLSTM_THREADS": "1"}) as cluster, Client(cluster) as client:
        summary = sweep(sim["csv"], GRID, sim["base"], out=tmp_path / "c", partition_flights=1, client=client,
                        scheduler="local", progress=False)
    pd.testing.assert_frame_equal(read_sweep(tmp_path / "c"), read_sweep(in_process["out"]), check_exact=True)
    pd.testing.assert_frame_equal(summary, in_process["summary"], check_exact=True)
    run = json.loads((tmp_path / "c" / "run.json").read_text())
    assert run["outcome"] == "ok" and run["scale"]["partitions"] == 3 and run["scale"]["tasks"] == 6
    assert events.count(1) == 6 and max(np.cumsum(events)) == 2        # never more than 2 on the cluster
    assert [s["online_iters"] for s in run["settings"]] == [1, 2] and run["grid"] == {"online_iters": [1, 2]}


# -- atomic outputs and the command line ----------------------------------------------------------------

def test_an_interrupted_sweep_leaves_no_summary(sim, in_process, tmp_path, monkeypatch):
    out = tmp_path / "o"
    sweep(sim["csv"], {"thin_every": [1, 2]}, {**sim["base"].to_dict(), "models": ("cv",)}, out=out,
          progress=False)
    calls = []
    real = task.evaluate_partition

    def flaky(*args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(task, "evaluate_partition", flaky)
    with pytest.raises(KeyboardInterrupt):
        sweep(sim["csv"], {"thin_every": [1, 2]}, {**sim["base"].to_dict(), "models": ("cv",)}, out=out,
              overwrite=True, progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["run.json"]
    assert json.loads((out / "run.json").read_text())["outcome"] == "interrupted"
    assert not list(tmp_path.glob(".o.tmp-*"))          # the temporary folder is gone


def test_a_setting_without_a_long_enough_trajectory_is_left_out(sim, tmp_path, caplog):
    base = {**sim["base"].to_dict(), "models": ("cv",)}
    summary = sweep(sim["csv"], {"thin_every": [1, 3]}, base, out=tmp_path / "o", progress=False)
    assert list(summary.setting) == [0]            # every 3rd of 40 reports: 14 points, under 18
    assert "setting {'setting': 1, 'thin_every': 3}: no trajectory of at least 18 points" in caplog.text
    run = json.loads((tmp_path / "o" / "run.json").read_text())
    assert run["outcome"] == "ok" and run["settings"][1]["n_predictions"] == 0


def test_sweep_from_the_command_line(sim, tmp_path, capsys):
    out = tmp_path / "o"
    common = ["sweep", "--data", sim["csv"], "--models", "cv", "--checkpoint", sim["base"].checkpoint]
    argv = [str(a) for a in common + ["--out", out, "--set", "thin-every=1,2", "--partition-flights", 2]]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "2 settings x 2 partitions = 4 tasks" in printed
    assert sorted(p.name for p in out.iterdir()) == ["cleaning_log.csv", "predictions", "run.json",
                                                     "sweep_summary.csv"]
    summary = pd.read_csv(out / "sweep_summary.csv")
    assert list(summary.columns[:3]) == ["setting", "thin_every", "model"] and list(summary.thin_every) == [1, 2]
    assert set(pd.read_csv(out / "cleaning_log.csv").thin_every) <= {1, 2}
    assert cli.main(argv) == 2                                          # earlier results: refused
    assert "holds earlier results" in capsys.readouterr().err
    for extra, message in [([], "sweep needs at least one --set"), (["--set", "thin_every"], "give NAME=V1,V2"),
                           (["--set", "online_iters=1,x"], "'x' is not an integer"),
                           (["--set", "thin_every=0"], "must be an integer >= 1, not 0")]:
        rc = cli.main([str(a) for a in common + ["--out", tmp_path / "bad"]] + extra)
        err = capsys.readouterr().err
        assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
