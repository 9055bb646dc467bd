import json

import numpy as np
import pandas as pd
import pytest

from rlstm_utils.data import simulate, sources
from rlstm_utils.data.schema import REQUIRED, DataError


def test_adsb_real_schema_and_units():
    df = sources.adsb_real(samples=("rega_zh", "samu31"), max_alt_m=1000.0)
    assert list(df.columns[:6]) == list(REQUIRED)
    assert set(df.flight_id) == {"rega_zh-4b43ac", "samu31-39ac45"}
    assert df.alt.max() < 1000.0                          # metres, after conversion from feet
    raw = __import__("traffic.data.samples", fromlist=["x"]).samu31.data
    ft = float(raw.altitude.iloc[0])
    assert df[df.flight_id == "samu31-39ac45"].alt.iloc[0] == pytest.approx(ft * 0.3048)
    assert (df.groupby("flight_id").t.min() == 0).all()


def test_adsb_real_collection_is_one_flight_per_aircraft():
    df = sources.adsb_real(samples=("quickstart",))
    assert df.flight_id.str.startswith("quickstart-").all()
    assert df.flight_id.nunique() > 100
    assert df.gs.max() < 160 * 1852 / 3600 + 1e-6


def test_uav_sim_is_deterministic_and_mirrors_the_paper(uav_sim_corpus):
    a, b = simulate.simulate(10, seed=4), simulate.simulate(10, seed=4)
    pd.testing.assert_frame_equal(a, b)
    assert not a.equals(simulate.simulate(10, seed=5))
    full = uav_sim_corpus                                       # simulate.simulate()
    sizes = full.groupby("traj_id").size()
    assert len(sizes) == 74 and (sizes > 25).all()
    dt = full.groupby("traj_id").t.diff().dropna()
    assert 2.0 <= dt.median() <= 3.0
    assert set(full.vehicle) == {"multirotor", "fixed-wing"}


def test_uav_sim_noise_and_altitude_steps():
    df = simulate.simulate(3, seed=1, config=simulate.SimConfig(alt_step_ft=25.0))
    step = 25 * 0.3048
    assert np.allclose(np.round(df.alt / step) * step, df.alt)
    err = np.hypot((df.lat - df.lat_true) * 111_000, (df.lon - df.lon_true) * 90_000)
    assert 0.5 < err.mean() < 10                          # a few metres of GNSS noise


def write(tmp_path, text, name="in.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_read_csv_with_mapping_and_units(tmp_path):
    p = write(tmp_path, "icao24,time,latitude,longitude,baroaltitude\n"
                        "abc,2021-01-01T00:00:00Z,47.0,8.0,1000\nabc,2021-01-01T00:00:02Z,47.001,8.0,1010\n")
    df = sources.read_csv(p, columns={"icao24": "flight_id", "time": "t", "latitude": "lat",
                                      "longitude": "lon", "baroaltitude": "alt"},
                          time_unit="datetime", alt_unit="ft")
    assert df.t.tolist() == [0.0, 2.0]
    assert df.alt.iloc[0] == pytest.approx(304.8)
    assert df.traj_id.tolist() == ["abc", "abc"]


HEAD = "traj_id,flight_id,t,lat,lon,alt\n"


@pytest.mark.parametrize("text, column, line", [
    ("traj_id,t,lat,lon\na,0,47,8\n", "alt", None),                       # missing column
    (HEAD + "a,a,0,47,8,100\na,a,2,north,8,100\n", "lat", 3),               # non-numeric, file line 3
    (HEAD + "a,a,0,47,8,100\n\na,a,2,north,8,100\n", "lat", 4),             # a blank line counts
    (HEAD + "a,a,0,47,8,100\n,a,2,47,8,100\n", "traj_id", 3),                # missing identifier
    ("flight_id,t,lat,lon,alt\na,0,47,8,100\n,2,47,8,100\n", "flight_id", 3),   # not reported as traj_id
])
def test_read_csv_errors_name_column_and_line(tmp_path, text, column, line):
    p = write(tmp_path, text)
    with pytest.raises(DataError) as err:
        sources.read_csv(p)
    msg = str(err.value)
    assert str(p) in msg and f"column '{column}'" in msg
    if line is not None:
        assert f"line {line}" in msg and err.value.line == line


def test_ids_are_text(tmp_path):
    rows = "".join(f"{fid},{k * 2},47.{k},8,100\n" for fid in ("007", "7", "1e3", "1000") for k in range(3))
    df = sources.read_csv(write(tmp_path, "flight_id,t,lat,lon,alt\n" + rows))
    assert list(dict.fromkeys(df.flight_id)) == ["007", "7", "1e3", "1000"]
    assert df.traj_id.nunique() == 4


def test_na_text_is_an_id_but_missing_as_a_number(tmp_path):
    df = sources.read_csv(write(tmp_path, HEAD + "NA,NA,0,47,8,NA\n"))
    assert df.traj_id.iloc[0] == "NA" and np.isnan(df.alt.iloc[0])


def test_duplicate_column_names_are_an_error(tmp_path):
    p = write(tmp_path, "traj_id,flight_id,t,lat,lon,alt,lat\na,a,0,47,8,100,48\n")
    with pytest.raises(DataError, match=r"'lat' appears twice \(columns 4 and 7\)") as err:
        sources.read_csv(p)
    assert str(p) in str(err.value)


def test_mapping_onto_an_existing_column_is_an_error(tmp_path):
    p = write(tmp_path, HEAD + "a,a,0,47,8,100\n")
    with pytest.raises(DataError, match="two columns named 'lat'"):
        sources.read_csv(p, columns={"lon": "lat"})


def test_mapped_column_must_exist(tmp_path):
    p = write(tmp_path, HEAD + "a,a,0,47,8,100\n")
    with pytest.raises(DataError, match=r"\['foo'\] not in the file"):
        sources.read_csv(p, columns={"foo": "bar"})


@pytest.mark.parametrize("items, match", [
    (["lat"], "expected FILE_COLUMN=SCHEMA_NAME"), (["=lat"], "expected"), (["latitude="], "expected"),
    (["a=lat", "a=lon"], "mapped twice"), (["a=lat", "b=lat"], "both become 'lat'"),
])
def test_parse_column_mapping_errors(items, match):
    with pytest.raises(DataError, match=match):
        sources.parse_column_mapping(items)


def test_parse_column_mapping():
    assert sources.parse_column_mapping([" latitude = lat", "t=t"]) == {"latitude": "lat", "t": "t"}
    assert sources.parse_column_mapping(None) == {}


def test_utf8_bom_is_not_part_of_the_first_name(tmp_path):
    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbf" + (HEAD + "a,a,0,47,8,100\n").encode())
    assert sources.read_csv(p).traj_id.tolist() == ["a"]


def _gzip(p):
    import gzip

    p.write_bytes(gzip.compress((HEAD + "a,a,0,47,8,100\n").encode()))


@pytest.mark.parametrize("make, match", [
    (lambda p: p.write_bytes(bytes(range(256)) * 4), "binary"),
    (_gzip, "gzip"),
    (lambda p: p.mkdir(), "folder"),
    (lambda p: None, "not found"),
    (lambda p: p.write_bytes((HEAD + "a,a,0,47,8,100\nb\xe9,a,2,47,8,100\n").encode("latin-1")), "UTF-8"),
    (lambda p: p.write_text(HEAD + "a,a,0,47,8,100,5,6\n"), "more fields than the 6 columns"),
    (lambda p: p.write_text(HEAD + "a,a,0,47,8,100\na,a,2,47,8,100,5\n"), "not a readable CSV"),
])
def test_unreadable_files_are_clean_errors(tmp_path, make, match):
    p = tmp_path / "in.csv"
    make(p)
    with pytest.raises(DataError, match=match) as err:
        sources.read_csv(p)
    assert str(p) in str(err.value)


def test_not_utf8_names_the_line(tmp_path):
    p = tmp_path / "in.csv"
    p.write_bytes((HEAD + "a,a,0,47,8,100\nb\xe9,a,2,47,8,100\n").encode("latin-1"))
    with pytest.raises(DataError, match="line 3"):
        sources.read_csv(p)


@pytest.mark.parametrize("kw", [{"time_unit": "h"}, {"alt_unit": "km"}])
def test_unknown_units_are_errors(tmp_path, kw):
    with pytest.raises(DataError, match="must be one of"):
        sources.read_csv(write(tmp_path, HEAD + "a,a,0,47,8,100\n"), **kw)


@pytest.mark.parametrize("text", ["", "traj_id,flight_id,t,lat,lon,alt\n"])
def test_read_csv_empty(tmp_path, text):
    with pytest.raises(DataError, match="empty"):
        sources.read_csv(write(tmp_path, text))


def test_read_csv_missing_file(tmp_path):
    with pytest.raises(DataError, match="not found"):
        sources.read_csv(tmp_path / "nope.csv")


def test_materialise_writes_once_and_never_overwrites(tmp_path):
    csv = sources.materialise("uav-sim", root=tmp_path, n_trajectories=3, seed=0)
    before = (csv.read_bytes(), csv.stat().st_mtime_ns)
    again = sources.materialise("uav-sim", root=tmp_path, n_trajectories=3, seed=0)
    assert again == csv and (csv.read_bytes(), csv.stat().st_mtime_ns) == before
    with pytest.raises(FileExistsError, match="never overwritten"):
        sources.materialise("uav-sim", root=tmp_path, n_trajectories=4, seed=0)
    assert json.loads((csv.parent / "source.json").read_text())["params"]["n_trajectories"] == 3
    back = sources.read_raw("uav-sim", root=tmp_path)
    assert len(back) == len(simulate.simulate(3, seed=0))
