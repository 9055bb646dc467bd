from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rlstm_utils.data import cleaning, geo, heldout, sources
from rlstm_utils.data.schema import REQUIRED, validate


def _samples_dir() -> Path:
    from traffic.data import samples

    return Path(samples.__file__).parent


def test_heldout_samples_are_disjoint_from_adsb_real_and_exist():
    held = [s for names in heldout.HELDOUT_SAMPLES.values() for s in names]
    assert len(held) == len(set(held)) == 44
    assert not set(held) & (set(sources.EMS_SAMPLES) | set(sources.COLLECTIONS))
    root = _samples_dir()
    for group, names in heldout.HELDOUT_SAMPLES.items():
        on_disk = sorted(f.name[:-len(".json.gz")] for f in (root / group).glob("*.json.gz"))
        assert sorted(names) == on_disk, group                  # every sample of the group, nothing else
    for used in sources.EMS_SAMPLES + sources.COLLECTIONS:      # adsb-real's files are elsewhere
        assert not any((root / g / f"{used}.json.gz").exists() for g in heldout.HELDOUT_SAMPLES)


def test_heldout_real_is_raw_tidy_and_shares_no_aircraft_with_adsb_real():
    df = heldout.heldout_real(["surveys", "gliders"])
    assert list(df.columns[:6]) == list(REQUIRED)
    validate(df)
    assert set(df.source.str.split("/").str[0]) == {"surveys", "gliders"}
    assert df.source.nunique() == 17 and (df.groupby("flight_id").t.min() == 0).all()
    from traffic.data import samples

    raw = samples.liguria.data
    got = df[df.source == "surveys/liguria"]
    assert len(got) == len(raw)                                  # raw: nothing dropped
    assert got.alt.to_numpy() == pytest.approx(raw.altitude.to_numpy() * sources.FEET)
    pix = df[df.source == "surveys/pixair_toulouse"].t
    assert (pix.diff().dropna() > 0).all()                      # stored newest-first, returned in time order
    assert not set(df.flight_id.str.split("-").str[-1]) & set(samples.quickstart.data.icao24)
    low = heldout.heldout_real("gliders", max_alt_m=1000.0, max_gs_kt=60.0)
    assert low.alt.max() < 1000.0 and low.gs.max() < 60 * sources.KNOT and len(low) < len(df)
    with pytest.raises(ValueError, match="unknown held-out group"):
        heldout.heldout_real("ambulances")


@pytest.fixture(scope="module")
def cases():
    return heldout.geometry_cases(seed=0)


def _case(df, name):
    return df[df.case == name]


def test_geometry_cases_validate_and_are_deterministic(cases):
    validate(cases)
    assert cases.case.nunique() == cases.traj_id.nunique() == cases.flight_id.nunique() == 10
    assert {"lat_true", "lon_true", "alt_true"} <= set(cases.columns)
    pd.testing.assert_frame_equal(cases, heldout.geometry_cases(seed=0))
    assert not cases.lat.equals(heldout.geometry_cases(seed=1).lat)
    assert cases.lon.between(-180, 180).all() and cases.lat.between(-90, 90).all()
    dt = cases.groupby("case").t.diff()
    regular = cases.case != "irregular_intervals"
    assert dt[regular].min() >= 2.0 and dt[regular].max() <= 3.0
    irr = dt[~regular].dropna()
    assert irr.min() >= 1.0 and irr.max() <= 8.0 and irr.max() > 6.0
    clean, _ = cleaning.clean(cases, cleaning.CleaningConfig(min_points=18))
    assert set(clean.flight_id) == set(cases.flight_id)             # every case survives the evaluator's cleaning


def test_geometry_cases_cross_the_antimeridian_and_poles(cases):
    for name in ("straight_antimeridian", "turn_antimeridian"):
        lon = _case(cases, name).lon_true
        assert (lon > 179.9).any() and (lon < -179.9).any() and lon.abs().min() > 179.0, name
    line = _case(cases, "straight_antimeridian").lon_true
    assert line.iloc[0] == pytest.approx(179.9, abs=0.01) and line.iloc[-1] == pytest.approx(-179.9, abs=0.01)
    turn = _case(cases, "turn_antimeridian").lon_true
    assert (np.sign(turn).diff().fillna(0) != 0).sum() >= 4         # 2.5 turns: crosses it again and again
    for name, pole in (("straight_over_north_pole", 90.0), ("straight_over_south_pole", -90.0)):
        g = _case(cases, name)
        e, n, _ = geo.geodetic_to_enu(g.lat_true, g.lon_true, 0.0, pole, 0.0, 0.0)
        assert np.hypot(e, n).min() < 60.0                            # passes over the pole
        assert e[0] * e[-1] + n[0] * n[-1] < 0                        # and comes out on the other side
        assert abs(((g.lon_true.iloc[-1] - g.lon_true.iloc[0]) + 180) % 360 - 180) == pytest.approx(180, abs=1)
    for name, lat in (("straight_near_north_pole", 89.5), ("straight_near_south_pole", -89.5)):
        g = _case(cases, name)
        assert g.lat_true.mean() == pytest.approx(lat, abs=0.01) and np.ptp(g.lon_true) > 5.0


def test_geometry_cases_have_sane_speeds(cases):
    expected = {"climb": 25.0, "hover": 0.0}
    for name, g in cases.groupby("case"):
        true = geo.ground_speed(g.lat_true, g.lon_true, g.t)[1:]
        noisy = geo.ground_speed(g.lat, g.lon, g.t)[1:]
        v = expected.get(name, heldout.SPEED_MS)
        assert true == pytest.approx(v, abs=0.1), name              # the turn's chords: 39.96 m/s
        assert np.median(noisy) == pytest.approx(v, abs=1.5), name
        assert noisy.max() < v + 6.0, name
        assert np.abs(g.alt - g.alt_true).max() < 5.0, name
    climb = _case(cases, "climb")
    assert np.polyfit(climb.t, climb.alt_true, 1)[0] == pytest.approx(4.0)
    hover = _case(cases, "hover")
    e, n, _ = geo.geodetic_to_enu(hover.lat, hover.lon, 0.0, hover.lat_true, hover.lon_true, 0.0)
    assert 0.5 < np.sqrt(np.mean(e ** 2 + n ** 2)) < 8.0             # only GNSS noise moves it
