"""Unit hints on generated flights: right units say nothing, each wrong unit names its option."""
import logging

import numpy as np
import pandas as pd
import pytest
from conftest import make_traj

from rlstm_utils.data import cleaning, heldout, hints

SEEDS = range(8)


def _flights(rng, dt):
    parts = []
    for k in range(3):
        df = make_traj(40, f"f{k}", dt=dt * float(rng.uniform(0.8, 1.2)), v_north=float(rng.uniform(5, 30)))
        df["alt"] = 100 + np.cumsum(rng.normal(0, 3.0, len(df))) + float(rng.uniform(0, 300))
        parts.append(df)
    return pd.concat(parts, ignore_index=True)


@pytest.mark.parametrize("seed", SEEDS)
def test_right_units_give_no_hint(seed):
    rng = np.random.default_rng(seed)
    assert hints.unit_hints(_flights(rng, dt=float(rng.uniform(0.5, 5)))) == []


@pytest.mark.parametrize("seed", SEEDS)
def test_milliseconds_given_as_seconds(seed, caplog):
    rng = np.random.default_rng(seed)
    df = _flights(rng, dt=float(rng.uniform(0.5, 5)))
    with caplog.at_level(logging.WARNING, logger="rlstm_utils.data.hints"):
        got = hints.unit_hints(df.assign(t=df.t * 1000))
    assert any("--time-unit ms" in h for h in got) and "--time-unit ms" in caplog.text


@pytest.mark.parametrize("seed", SEEDS)
def test_seconds_given_as_milliseconds(seed):
    rng = np.random.default_rng(seed)
    df = _flights(rng, dt=float(rng.uniform(0.5, 5)))
    got = hints.unit_hints(df.assign(t=df.t / 1000), time_unit="ms")      # declared ms, read as ms
    assert got and "--time-unit s" in got[0]


@pytest.mark.parametrize("unit, per_second", [("us", 1e6), ("ns", 1e9)])
@pytest.mark.parametrize("declared, declared_per_second", [("s", 1.0), ("ms", 1e3)])
def test_micro_and_nanoseconds_are_hinted_by_their_own_unit(unit, per_second, declared, declared_per_second):
    df = _flights(np.random.default_rng(0), dt=2.0)
    read = df.assign(t=df.t * per_second / declared_per_second)          # what reading them in `declared` gives
    got = hints.unit_hints(read, time_unit=declared)
    assert got and got[0].endswith(f"use --time-unit {unit}")


@pytest.mark.parametrize("seed", SEEDS)
def test_feet_levels_given_as_metres(seed):
    rng = np.random.default_rng(seed)
    df = _flights(rng, dt=2.0)
    ft = np.round(df.alt / 0.3048 / 25) * 25                 # barometric altitude, 25 ft steps
    assert any("--alt-unit ft" in h for h in hints.unit_hints(df.assign(alt=ft)))
    assert hints.unit_hints(df.assign(alt=ft * 0.3048)) == []  # the same, converted: no hint


def test_absurd_climb_rates_hint_feet():
    df = make_traj(40)
    df["alt"] = 100 + 150 * np.sin(np.arange(40))            # +-150 "m" every 2 s
    assert any("vertical rates" in h and "--alt-unit ft" in h for h in hints.unit_hints(df))


def test_empty_result_hint_names_rules_and_units():
    df = make_traj(40)
    raw = df.assign(t=df.t * 1000)                              # ms as s: every report is its own piece
    out, clog = cleaning.clean(raw, cleaning.CleaningConfig(min_points=18))
    assert out.empty
    msg = hints.no_trajectory_hint(raw, clog, 18)
    assert "at least 18 points" in msg and "too_short" in msg and "--time-unit ms" in msg


def test_longitudes_in_the_0_360_convention_are_named():
    g = heldout.geometry_cases(seed=3)
    turn = g[g.case == "turn_antimeridian"][["traj_id", "t", "lat", "lon", "alt"]]
    got = hints.unit_hints(turn.assign(lon=turn.lon % 360))
    assert any("0..360 convention" in h for h in got)
    assert not any("0..360" in h for h in hints.unit_hints(turn))        # -180..180 across the antimeridian: fine


@pytest.mark.parametrize("per_second, unit", [(1, "s"), (1000, "ms")])
def test_numbers_read_as_datetimes_name_their_unit_not_feet(tmp_path, per_second, unit):
    from rlstm_utils.data import sources
    from rlstm_utils.data.schema import DataError

    df = make_traj(40).assign(t=lambda d: (1_767_261_600 + d.t) * per_second)      # UNIX times, numbers
    path = tmp_path / "unix.csv"
    df.to_csv(path, index=False)
    with pytest.raises(DataError, match=f"the times are numbers.*use --time-unit {unit} .*line 2") as err:
        sources.read_csv(path, time_unit="datetime")
    assert "--alt-unit" not in str(err.value)
    assert len(sources.read_csv(path, time_unit=unit)) == 40
