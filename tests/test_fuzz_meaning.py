"""Settings checked for meaning, not only for being numbers, and typed input checked for precision: a
negative variance, a line through one point, an overflow, a float16 latitude or a float32 UNIX time is one
error naming the setting or the column, never a silent wrong result, a traceback or an overflow."""
import json

import numpy as np
import pandas as pd
import pytest

from rlstm_utils.cli import main
from rlstm_utils.core.errors import ConfigError, DataError
from rlstm_utils.encounters import scenario
from rlstm_utils.feeds import sbs
from rlstm_utils.predictors.kinematics import ConstantVelocity, KalmanCV
from rlstm_utils.scale.inputs import read_parquet
from rlstm_utils.surveillance import predict
from rlstm_utils.surveillance.conflicts import calibrate


@pytest.fixture(scope="module")
def enc(tmp_path_factory):
    root = tmp_path_factory.mktemp("meaning")
    df, _ = scenario.encounters(seed=3, n_pairs=2, n_distractors=2)
    sbs.write_sbs(df, root / "enc.sbs")
    return {"root": root, "df": df, "sbs": root / "enc.sbs"}


def _follow(capsys, *argv):
    code = main(["follow", *map(str, argv)])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


@pytest.mark.parametrize("model, params, message", [
    ("kf", {"q_h": 0.5, "r_h": -5.0, "q_v": 0.1, "r_v": 1.0}, "'r_h' must be a measurement variance > 0"),
    ("cv", {"m": 1}, "'m' must be an integer from 2 to 32"),
    ("ca", {"m": 2}, "a parabola needs 3 points"),
    ("kf", {"q_h": 1e308, "r_h": 3.0, "q_v": 0.1, "r_v": 1.0}, "'q_h' must be a process-noise density"),
    ("imm", {"q_h": 0.5, "r_h": 3.0, "omega": 0.1, "p_switch": 1e308, "q_v": 0.1, "r_v": 1.0},
     "'p_switch' must be a probability in [0, 1]"),
])
def test_motion_settings_without_meaning_are_one_line_naming_the_file(enc, capsys, tmp_path, model, params, message):
    path = tmp_path / "physics.json"
    path.write_text(json.dumps({model: {"params": params, "horizon": 2}}))
    code, err = _follow(capsys, "--replay", enc["sbs"], "--motion-params", path, "--predictor", model)
    assert code == 3 and message in err and str(path) in err and len(err.strip().splitlines()) == 1


def test_a_motion_model_made_in_code_refuses_meaningless_settings():
    with pytest.raises(ConfigError, match="'r_h' must be a measurement variance"):
        KalmanCV(q_h=0.5, r_h=-5.0, q_v=0.1, r_v=1.0)
    with pytest.raises(ConfigError, match="'m' must be an integer from 2"):
        ConstantVelocity(m=1)


@pytest.mark.parametrize("option, value, message", [
    ("--speed", "1e-300", "--speed must be a number from 0.001 to 1e6"),
    ("--grid-m", "1e-300", "--grid-m must be a number of metres from 10 to 1,000,000"),
    ("--grid-m", "1e300", "--grid-m must be a number of metres from 10 to 1,000,000"),
    ("--expire", "1e308", "--expire must be a number of seconds > 0 and <= 86,400"),
    ("--p-alert", "1.5", "--p-alert must be a probability > 0 and <= 1"),
])
def test_extreme_options_are_refused_with_the_allowed_range(enc, capsys, option, value, message):
    code, err = _follow(capsys, "--replay", enc["sbs"], option, value)
    assert code == 2 and message in err


@pytest.mark.parametrize("value", ["1e308", "1e7", "0"])
def test_extreme_horizons_are_a_usage_error_with_the_allowed_range(enc, capsys, value):
    with pytest.raises(SystemExit) as stop:
        main(["follow", "--replay", str(enc["sbs"]), "--horizons", value])
    assert stop.value.code == 2 and "horizons must be seconds > 0 and <= 300" in capsys.readouterr().err


def test_calibrating_at_level_zero_gives_no_radius_not_an_infinite_one(enc):
    radius = calibrate(predict.motion("cv"), enc["df"], level=0.0)
    assert radius.horizontal == radius.vertical == tuple(0.0 for _ in radius.lags)
    with pytest.raises(ValueError, match=r"level must be in \[0, 1\)"):
        calibrate(predict.motion("cv"), enc["df"], level=1.0)


def _parquet(tmp_path, **types):
    t = 1.767e9 + np.arange(40) * 2.0
    df = pd.DataFrame({"flight_id": "a", "t": t, "lat": 36.0 + np.arange(40) * 1e-4, "lon": 120.0, "alt": 100.0})
    for col, dtype in types.items():
        df[col] = df[col].astype(dtype)
    path = tmp_path / "in.parquet"
    df.to_parquet(path)
    return path


@pytest.mark.parametrize("types, message", [
    ({"lat": "float16"}, "stored as float16, which steps by"),
    ({"lat": "bool"}, "a bool column (true/false), not numbers"),
    ({"t": "float32"}, "stored as float32, which steps by 128"),
    ({"lon": "float16"}, "too coarse for 'lon'"),
])
def test_a_parquet_column_too_coarse_for_its_values_is_refused_naming_it(tmp_path, types, message):
    with pytest.raises(DataError, match="column") as err:
        read_parquet(_parquet(tmp_path, **types))
    assert message in str(err.value) and list(types)[0] in str(err.value)


def test_float32_positions_and_float64_times_are_fine(tmp_path):
    df = read_parquet(_parquet(tmp_path, lat="float32", alt="float32"))
    assert len(df) == 40 and df.lat.dtype == float


def test_times_in_microseconds_are_read_with_their_unit(tmp_path):
    df = pd.DataFrame({"flight_id": "a", "t": (np.arange(40) * 2e6).astype(np.int64), "lat": 36.0, "lon": 120.0,
                       "alt": 100.0})
    path = tmp_path / "us.csv"
    df.to_csv(path, index=False)
    from rlstm_utils.data import sources

    assert sources.read_csv(path, time_unit="us").t.diff().dropna().eq(2.0).all()


def test_a_clear_threshold_above_the_alert_threshold_is_refused(enc, capsys):
    code, err = _follow(capsys, "--replay", enc["sbs"], "--p-alert", "0.02", "--p-clear", "0.5")
    assert code == 2 and "--p-clear 0.5 must be at most --p-alert 0.02" in err
