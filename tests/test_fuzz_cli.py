"""Nothing silent on the command line and in scoring: honest scores, atomic self-describing outputs, order
independence, 18-point flights, every bad option one line and a non-zero exit, clean interrupts.

Runs on a tiny checkpoint made here (an untrained 2-copy LSTM, a fitted scaler, the CV motion
model), so nothing needs ``make report``.
"""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from rlstm_utils import cli
from rlstm_utils.core import paths, validate
from rlstm_utils.core.config import EvalConfig
from rlstm_utils.core.errors import ConfigError
from rlstm_utils.data import normalise, simulate
from rlstm_utils.learning import checkpoints, models
from rlstm_utils.predictors import baselines, kinematics
from rlstm_utils.studies import evaluate, results_folder, user_data

PY = [sys.executable, "-m", "rlstm_utils"]


@pytest.fixture(scope="module")
def ck(tmp_path_factory):
    """A checkpoint folder (scaler.json, models/lstm.pt+json, models/physics.json) and a data file."""
    root = tmp_path_factory.mktemp("ck")
    df = simulate.simulate(n_trajectories=4, seed=3)
    frame = normalise.ZScore.fit(df)
    frame.save(root / "scaler.json")
    checkpoints.save(models.build("lstm", 2, seeds=[1, 2]), root / "models" / "lstm", seeds=[1, 2], scaler=frame)
    baselines.save({"cv": kinematics.ConstantVelocity()}, root / "models" / "physics.json", 2)
    data = root / "sim.csv"
    df.to_csv(data, index=False)
    return dict(root=root, data=data, df=df)


def run_main(*argv):
    """``python -m rlstm_utils ARGV`` in-process: the exit status (stderr is captured by the caller)."""
    return cli.main([str(a) for a in argv])


def cfg(ck, **kw):
    return EvalConfig(checkpoint=ck["root"], models=kw.pop("models", ("cv", "rlstm")), online_iters=2, **kw)


# -- honest scoring ---------------------------------------------------------------------------------

def test_a_diverged_copy_is_counted_not_averaged(ck, tmp_path):
    """One NaN prediction: n_invalid 1, the mean over the others unchanged, no placeholder."""
    win = evaluate.make_windows(ck["df"], 15, 2)
    good = evaluate.score(win.X[:, -2:], win, "hold", 0)
    bad_pred = win.X[:, -2:].copy()
    bad_pred[0, 0] = np.nan
    bad_pred[1, 1, 0] = 120.0                                   # off the globe
    bad = evaluate.score(bad_pred, win, "hold", 0)
    assert int((~bad.on_globe).sum()) == 2 and bad.j3d_geodesic_m.isna().sum() == 2
    s = user_data.summarise(bad)
    assert list(s.columns) == ["model", "kind", "n_predictions", "n_invalid", "j3d_geodesic_m", "mae_north_m",
                               "mae_east_m", "mae_up_m"]
    assert s.n_invalid.iloc[0] == 2 and s.n_predictions.iloc[0] == len(good)
    keep = bad.j3d_geodesic_m.notna()
    assert s.j3d_geodesic_m.iloc[0] == pytest.approx(good.j3d_geodesic_m[keep].mean(), rel=1e-12)
    assert s.j3d_geodesic_m.iloc[0] < 1e4                       # no ~13,600 km placeholder in the mean
    np.testing.assert_array_equal(bad.j3d_geodesic_m[keep], good.j3d_geodesic_m[keep])
    t = evaluate.trajectory_summary(bad)
    assert t.invalid.sum() == 2 and np.isfinite(t.j3d_geodesic_m).all()


# -- atomic, self-describing outputs ------------------------------------------------------------------

def test_run_json_and_refusal_of_earlier_results(ck, tmp_path):
    out = tmp_path / "out"
    summary = user_data.evaluate_file(ck["data"], out, cfg(ck), command=["test"])
    written = sorted(n for n in results_folder.RESULTS     # horizons.csv: with --horizons only; the others: sweeps
                     if n not in ("horizons.csv", "predictions", "sweep_summary.csv"))
    assert sorted(p.name for p in out.iterdir()) == written
    run = json.loads((out / "run.json").read_text())
    assert run["outcome"] == "ok" and run["command"] == ["test"] and run["version"]
    assert run["data"]["sha256"] == checkpoints.sha256(ck["data"])
    assert run["checkpoint"]["files"]["models/lstm.pt"] == checkpoints.sha256(ck["root"] / "models" / "lstm.pt")
    assert run["config"]["online_iters"] == 2 and run["started"] <= run["ended"]
    assert list(summary.model) and not list(tmp_path.glob(".out.tmp-*"))       # no temporary folder left
    with pytest.raises(ConfigError, match="--overwrite"):
        user_data.evaluate_file(ck["data"], out, cfg(ck))
    user_data.evaluate_file(ck["data"], out, cfg(ck, models=("cv",)), overwrite=True)
    assert set(pd.read_csv(out / "summary.csv").model) == {"cv"}


def test_a_failed_run_leaves_no_summary_and_says_why(ck, tmp_path):
    out = tmp_path / "out"
    user_data.evaluate_file(ck["data"], out, cfg(ck, models=("cv",)))
    bad = tmp_path / "bad.csv"
    bad.write_text("traj_id,t,lat,lon,alt\na,0,47.0,8.0,500\na,2,forty-seven,8.0,500\n")
    with pytest.raises(Exception, match="line 3"):
        user_data.evaluate_file(bad, out, cfg(ck), overwrite=True)
    assert not (out / "summary.csv").exists() and not (out / "predictions.csv").exists()
    assert json.loads((out / "run.json").read_text())["outcome"].startswith("error: ")
    assert not list(tmp_path.glob(".out.tmp-*"))


def test_interrupt_inside_the_run_leaves_no_summary(ck, tmp_path, monkeypatch):
    out = tmp_path / "out"

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(user_data.evaluate, "score_predictors", interrupted)
    with pytest.raises(KeyboardInterrupt):
        user_data.evaluate_file(ck["data"], out, cfg(ck))
    assert sorted(p.name for p in out.iterdir()) == ["cleaning_log.csv", "run.json"]
    assert json.loads((out / "run.json").read_text())["outcome"] == "interrupted"


# -- order independence, 18 points -------------------------------------------------------------------

def test_row_order_never_changes_a_result(ck, tmp_path):
    df = ck["df"]
    rng = np.random.default_rng(0)
    # interleave the trajectories' rows (each trajectory keeps its own order), or reverse their order
    interleaved = pd.concat([g.assign(_k=np.arange(len(g)) + rng.random()) for _, g in
                             df.groupby("traj_id", sort=False)]).sort_values("_k", kind="stable").drop(columns="_k")
    assert interleaved.traj_id.iloc[:4].nunique() > 1                 # really interleaved
    files = {"plain": df, "reversed": pd.concat([g for _, g in df.groupby("traj_id", sort=False)][::-1]),
             "interleaved": interleaved}
    summaries = {}
    for name, d in files.items():
        d.to_csv(tmp_path / f"{name}.csv", index=False)
        summaries[name] = user_data.evaluate_file(tmp_path / f"{name}.csv", tmp_path / name,
                                                  cfg(ck)).sort_values("model").reset_index(drop=True)
    for name in ("reversed", "interleaved"):
        pd.testing.assert_frame_equal(summaries[name], summaries["plain"], check_exact=True)


def test_interleaving_a_files_rows_gives_the_same_summary_bytes(ck, tmp_path):
    """Not only equal to 15 digits: the same bytes, because the sums run in one canonical order."""
    df = simulate.simulate(n_trajectories=30, seed=11)
    rng = np.random.default_rng(1)
    interleaved = pd.concat([g.assign(_k=np.arange(len(g)) + rng.random()) for _, g in
                             df.groupby("traj_id", sort=False)]).sort_values("_k", kind="stable").drop(columns="_k")
    written = []
    for name, d in (("plain", df), ("interleaved", interleaved)):
        d.to_csv(tmp_path / f"{name}.csv", index=False)
        user_data.evaluate_file(tmp_path / f"{name}.csv", tmp_path / name, cfg(ck, models=("cv",)))
        written.append((tmp_path / name / "summary.csv").read_bytes())
    assert written[0] == written[1]


def test_a_full_disk_during_evaluate_is_one_error_naming_out_and_leaves_no_results(ck, tmp_path, monkeypatch):
    import errno

    from rlstm_utils.core.errors import OutputError

    real = pd.DataFrame.to_csv

    def full(self, path=None, *a, **kw):
        if str(path).endswith("predictions.csv"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, path, *a, **kw)

    monkeypatch.setattr(pd.DataFrame, "to_csv", full)
    out = tmp_path / "out"
    with pytest.raises(OutputError, match=f"--out {out}: cannot write the results .No space left on device."):
        user_data.evaluate_file(ck["data"], out, cfg(ck, models=("cv",)))
    assert not (out / "summary.csv").exists() and not (out / "predictions.csv").exists()
    assert not list(tmp_path.glob(".out.tmp-*"))


def test_flights_of_exactly_18_points(ck, tmp_path):
    d18 = ck["df"].groupby("traj_id").head(18)
    d18.to_csv(tmp_path / "d18.csv", index=False)
    s = user_data.evaluate_file(tmp_path / "d18.csv", tmp_path / "out", cfg(ck, models=("cv", "lstm", "rlstm")))
    n = d18.traj_id.nunique()
    assert set(s.model) == {"cv", "lstm", "rlstm"}
    assert (s.n_invalid == 0).all() and np.isfinite(s.j3d_geodesic_m).all()
    pred = pd.read_csv(tmp_path / "out" / "predictions.csv")
    assert (pred.t == 17).all() and (pred.step == 1).all()              # point 18 from points 1..17
    assert s.set_index("model").n_predictions.to_dict() == {"cv": n, "lstm": 2 * n, "rlstm": 2 * n}
    d17 = ck["df"].groupby("traj_id").head(17)
    d17.to_csv(tmp_path / "d17.csv", index=False)
    with pytest.raises(Exception, match="no trajectory of at least 18 points"):
        user_data.evaluate_file(tmp_path / "d17.csv", tmp_path / "out17", cfg(ck))


def test_partial_windows_change_nothing_at_full_steps(ck):
    full = evaluate.make_windows(ck["df"], 15, 2)
    part = evaluate.make_windows(ck["df"], 15, 2, partial=True)
    assert len(part) == len(full) + ck["df"].traj_id.nunique()
    keep = np.isfinite(part.Y).all((1, 2))
    np.testing.assert_array_equal(part.X[keep], full.X)
    np.testing.assert_array_equal(part.Y[keep], full.Y)


# -- options and parameters: one line, non-zero exit ---------------------------------------------------

def bad_options(ck, tmp):
    d, c = ck["data"], ck["root"]
    (tmp / "afile").write_text("x")
    ev = ["evaluate", "--data", d, "--checkpoint", c, "--models", "cv"]
    return [
        ev + ["--out", tmp / "o", "--online-iters", 0], ev + ["--out", tmp / "o", "--online-iters", -5],
        ev + ["--out", tmp / "o", "--repeats", 0], ev + ["--out", tmp / "o", "--repeats", -1],
        ev + ["--out", tmp / "o", "--repeats", 100], ev + ["--out", tmp / "o", "--thin-every", 0],
        ev + ["--out", tmp / "o", "--thin-every", -3], ev[:-2] + ["--out", tmp / "o", "--models", ""],
        ev[:-2] + ["--out", tmp / "o", "--models", "cv,nonsense"], ev + ["--out", tmp / "o", "--column", "lat"],
        ev + ["--out", tmp / "o", "--column", "foo=bar"], ev + ["--out", tmp / "afile"],
        ev + ["--out", tmp / "afile" / "sub"], ["evaluate", "--data", tmp, "--out", tmp / "o2", "--checkpoint", c],
        ["evaluate", "--data", d, "--out", tmp / "o3", "--checkpoint", tmp / "nothing"],
        ["simulate", "--out", tmp / "s.csv", "--n-trajectories", 0], ["simulate", "--out", tmp / "s.csv", "--seed", -1],
        ["simulate", "--out", tmp], ["simulate", "--out", tmp / "afile" / "s.csv"],
        ["report", "--jobs", 0], ["report", "--out", tmp / "afile"], ["index", "--out", tmp / "afile"],
        ["follow", "--replay", tmp / "nothing.csv"], ["follow", "--replay", d, "--speed", 0],
        ["follow", "--replay", d, "--level", 1.5], ["follow", "--replay", d, "--grid-m", -1],
        ["follow", "--replay", d, "--reconnect", -1], ["follow", "--replay", d, "--alerts", tmp],
        ["sbs", "--data", d, "--out", tmp],
    ]


def test_every_bad_option_is_one_line_and_a_non_zero_exit(ck, tmp_path, capsys):
    for argv in bad_options(ck, tmp_path):
        rc = run_main(*argv)
        err = capsys.readouterr().err
        lines = [x for x in err.splitlines() if x.startswith("error: ")]
        assert rc != 0 and len(lines) == 1, (argv, rc, err)
        assert "Traceback" not in err
    assert not (tmp_path / "o" / "summary.csv").exists()


@pytest.mark.heavy
@pytest.mark.slow
def test_bad_options_through_the_real_command_line(ck, tmp_path):
    """A sample of the table through ``python -m rlstm_utils`` (a process each, ~2 s)."""
    table = bad_options(ck, tmp_path)
    for argv in [table[i] for i in (0, 12)] + [["evaluate", "--data", ck["data"], "--out",
                                                               tmp_path / "o", "--online-iters", "abc"]]:
        r = subprocess.run(PY + [str(a) for a in argv], capture_output=True, text=True, cwd=paths.PROJECT_ROOT)
        assert r.returncode == 2, (argv, r.stderr)
        assert "Traceback" not in r.stderr and "error: " in r.stderr


@pytest.mark.parametrize("params, match", [
    (dict(window="abc"), "parameter 'window' must be an integer >= 0"),
    (dict(window=-5), "parameter 'window'"), (dict(dataset="nonsense"), "one of adsb-real, uav-sim"),
    (dict(profile="fast"), "one of paper, quick"), (dict(normalisation="global"), "one of train, history"),
    (dict(lr=-0.1), "'lr' must be a number >= 0"), (dict(lr=float("nan")), "'lr'"),
    (dict(epochs=1.5), "'epochs'"), (dict(repeats=True), "'repeats'"), (dict(archs="lstm,gpt"), "'archs'"),
    (dict(archs=""), "'archs'"), (dict(thin_every=0), "'thin_every'"), (dict(carry="yes"), "'carry'"),
    (dict(min_points=30, max_points=20), "'max_points'"), (dict(max_speed_ms=0), "'max_speed_ms'"),
    (dict(broadcast_interval_s=-2.0), "'broadcast_interval_s'"), (dict(level=1.0), "'level'"),
])
def test_bad_notebook_parameters_name_themselves(params, match):
    with pytest.raises(ConfigError, match=match):
        validate.check_parameters(**params)


def test_good_notebook_parameters_and_the_notebooks_call_the_check():
    validate.check_parameters(dataset="adsb-real", profile="quick", epochs=0, lr=0.0, window=15, thin_every=-1,
                              archs="mlp,rnn,lstm,bilstm", carry=False, data_root="", seed=3)
    validate.check_notebook({"window": 0, "In": [], "get_ipython": print})      # the rest is ignored
    for nb in sorted(paths.NOTEBOOKS.glob("0[1-7]_*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        i = next(i for i, c in enumerate(cells) if "parameters" in c["metadata"].get("tags", []))
        nxt = next(c for c in cells[i + 1:] if c["cell_type"] == "code")
        assert "check_notebook(globals())" in "".join(nxt["source"]), nb.name


def test_unwritable_output_is_a_config_error(tmp_path, monkeypatch):
    monkeypatch.setattr(validate.os, "access", lambda p, mode: False)      # as root, chmod would not bite
    with pytest.raises(ConfigError, match="not writable"):
        validate.check_output_path("--out", tmp_path / "x.csv")
    monkeypatch.setattr(results_folder.os, "access", lambda p, mode: False)
    with pytest.raises(ConfigError, match="not writable"):
        results_folder.check(tmp_path / "o")


def test_unit_mistake_ends_with_the_hint(ck, tmp_path, capsys):
    df = ck["df"].assign(t=ck["df"].t * 1000.0)                 # milliseconds, declared as seconds
    df.to_csv(tmp_path / "ms.csv", index=False)
    rc = run_main("evaluate", "--data", tmp_path / "ms.csv", "--out", tmp_path / "o", "--checkpoint", ck["root"],
                  "--models", "cv")
    err = capsys.readouterr().err
    assert rc == 2 and "--time-unit ms" in err.splitlines()[-1] and "Traceback" not in err


# -- clean interrupts -----------------------------------------------------------------------------------

@pytest.mark.heavy
@pytest.mark.slow
def test_sigterm_during_evaluate(ck, tmp_path):
    big = simulate.simulate(n_trajectories=12, seed=5)
    big.to_csv(tmp_path / "big.csv", index=False)
    out = tmp_path / "out"
    proc = subprocess.Popen(PY + ["evaluate", "--data", str(tmp_path / "big.csv"), "--out", str(out),
                                  "--checkpoint", str(ck["root"]), "--models", "cv,rlstm", "--online-iters", "20000"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=paths.PROJECT_ROOT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(p.name.startswith(".out.tmp-") for p in tmp_path.iterdir()):
        time.sleep(0.1)
    time.sleep(2.0)              # inside RLSTM's online loop, which at 20,000 iterations a step runs ~100 s
    assert proc.poll() is None, "finished before it could be interrupted"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err.strip().splitlines()[-1] == "interrupted", err
    assert "Traceback" not in err
    assert not (out / "summary.csv").exists() and not (out / "predictions.csv").exists()
    assert json.loads((out / "run.json").read_text())["outcome"] == "interrupted"
    assert not any(p.name.startswith(".out.tmp-") for p in tmp_path.iterdir())
