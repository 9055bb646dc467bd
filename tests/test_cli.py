"""simulate -> evaluate on the written file, and evaluate on malformed input."""
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from rlstm_utils import cli as commands
from rlstm_utils.core import paths
from rlstm_utils.studies import user_data

pytestmark = pytest.mark.slow      # runs notebooks or the CLI end to end (deselect: -m "not slow")


def cli(*args, env=None):
    """``python -m rlstm_utils ARGS`` in a process of its own (~5 s of imports each)."""
    return subprocess.run([sys.executable, "-m", "rlstm_utils", *map(str, args)], capture_output=True,
                          text=True, cwd=paths.PROJECT_ROOT, env=env)


def run_main(*args) -> int:
    """``python -m rlstm_utils ARGS`` in this process: the exit status; stdout and stderr go to the caller's
    ``capsys``. (The real command line is sampled in tests/test_fuzz_cli.py, and below where a fresh process
    is the point.)"""
    return commands.main([str(a) for a in args])


def test_simulate_then_evaluate(quick_report, tmp_path, capsys):
    csv = tmp_path / "uavs.csv"
    assert run_main("simulate", "--out", csv, "--seed", 9, "--n-trajectories", 3) == 0, capsys.readouterr().err
    assert pd.read_csv(csv).traj_id.nunique() == 3
    out = tmp_path / "eval"
    rc = run_main("evaluate", "--data", csv, "--out", out,
                  "--checkpoint", quick_report["data"] / "processed" / "uav-sim", "--online-iters", 5)
    assert rc == 0, capsys.readouterr().err
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary.model) == set(user_data.default_models())
    assert list(summary.columns) == ["model", "kind", "n_predictions", "n_invalid", "j3d_geodesic_m", "mae_north_m",
                                     "mae_east_m", "mae_up_m", "formulation"]
    pred = pd.read_csv(out / "predictions.csv")
    # every predictor (and every repeat) on the same (trajectory, t, step) rows
    per = pred.groupby(["model", "repeat"]).size()
    assert per.nunique() == 1
    assert summary.n_predictions.max() == per.max() * pred.groupby("model").repeat.nunique().max()
    assert (out / "cleaning_log.csv").exists()


def test_evaluate_reports_bad_input_clearly(quick_report, tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("traj_id,t,lat,lon,alt\na,0,47.0,8.0,500\na,2,forty-seven,8.0,500\n")
    rc = run_main("evaluate", "--data", bad, "--out", tmp_path / "o",
                  "--checkpoint", quick_report["data"] / "processed" / "uav-sim")
    err = capsys.readouterr().err
    assert rc == 2
    assert "column 'lat'" in err and "line 3" in err and str(bad) in err
    assert "Traceback" not in err


def test_evaluate_with_column_mapping_and_missing_checkpoint(tmp_path, capsys):
    f = tmp_path / "opensky.csv"
    f.write_text("icao24,time,latitude,longitude,baroaltitude\nabc,0,47,8,100\n")
    rc = run_main("evaluate", "--data", f, "--out", tmp_path / "o", "--checkpoint", tmp_path / "nothing",
                  "--column", "icao24=flight_id", "--column", "time=t", "--column", "latitude=lat",
                  "--column", "longitude=lon", "--column", "baroaltitude=alt")
    assert rc == 3 and "make report" in capsys.readouterr().err


def test_evaluate_warns_when_the_data_are_far_from_the_training_region(quick_report, tmp_path):
    """The warning is a log record, which reaches stderr through the handler a real process's ``main`` sets up
    (pytest's own handlers stand in for it in this process): evaluate runs in a process of its own."""
    csv = tmp_path / "uavs.csv"
    assert run_main("simulate", "--out", csv, "--n-trajectories", 2) == 0
    r = cli("evaluate", "--data", csv, "--out", tmp_path / "o", "--models", "cv",
            "--checkpoint", quick_report["data"] / "processed" / "adsb-real")
    assert r.returncode == 0 and "km from the centre" in r.stderr


@pytest.mark.heavy
def test_evaluate_from_a_fresh_clone_needs_no_report(tmp_path):
    """No data/processed, no cache: the learned predictor is the one shipped with the package (the ``at``
    formulation, which ``--horizons`` uses again; ``next`` is shipped beside it), nothing is trained, and the
    user's cache gets only what is calibrated on first use."""
    import os

    csv = tmp_path / "uavs.csv"
    assert run_main("simulate", "--out", csv, "--seed", 4, "--n-trajectories", 3) == 0
    env = {**os.environ, "RLSTM_CACHE": str(tmp_path / "cache")}
    for formulation, extra in (("at", ("--horizons", "30")),):
        out = tmp_path / formulation
        r = cli("evaluate", "--data", csv, "--out", out, "--formulation", formulation, *extra, env=env)
        assert r.returncode == 0, r.stderr
        summary = pd.read_csv(out / "summary.csv")
        assert set(summary.model) == set(user_data.default_models(checkpoint=False))
        assert set(summary.kind) == {"learned", "motion"} and set(summary.formulation) == {formulation}
        assert summary.n_invalid.sum() == 0
    table = pd.read_csv(tmp_path / "at" / "horizons.csv")
    assert set(table.model) == set(user_data.default_models(checkpoint=False)) and (table.n_points > 0).all()
    assert table.mean_3d_m.notna().all() and table.coverage_h.notna().all() and table.n_invalid.sum() == 0
    assert (tmp_path / "cache" / "rlstm_utils").is_dir()
    assert not list((tmp_path / "cache" / "rlstm_utils").glob("beyond-*")), "trained although shipped"
    manifest = json.loads((tmp_path / "at" / "run.json").read_text())
    assert Path(manifest["default_model"]).name == "mix-at"


def test_report_params_are_read_as_json_and_unknown_names_are_refused():
    from rlstm_utils.cli.report import parse_params
    from rlstm_utils.core.errors import ConfigError

    assert parse_params(["extra_test=300", "normalisation=history"]) == {"extra_test": 300,
                                                                         "normalisation": "history"}
    with pytest.raises(ConfigError, match="extra_test"):        # the message lists the parameters that exist
        parse_params(["extra_tests=300"])
    with pytest.raises(ConfigError, match="NAME=VALUE"):
        parse_params(["extra_test"])
    with pytest.raises(ConfigError, match="option of its own"):
        parse_params(["dataset=uav-sim"])


def test_report_chapters_by_number_or_name():
    from rlstm_utils.cli.report import chapter_names
    from rlstm_utils.core.errors import ConfigError

    assert chapter_names(["6", "01", "02_normalisation"]) == ("01_data_cleaning", "02_normalisation", "06_beyond")
    assert chapter_names(None) is None
    with pytest.raises(ConfigError, match="07_surveillance"):
        chapter_names(["9"])
