"""Fuzz the data layer with small generated inputs (seeded numpy, no extra dependency).

Every case ends in one of two ways: a drop recorded in the cleaning log, or a
:class:`DataError` / :class:`CheckpointError` naming the file (and line where
there is one). Any other exception fails the test.
"""
import gzip
import json

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import make_traj

from rlstm_utils.data import cleaning, sources
from rlstm_utils.data.schema import DataError
from rlstm_utils.learning import checkpoints, models
from rlstm_utils.learning.checkpoints import CheckpointError

CFG = cleaning.CleaningConfig(min_points=5)
SEEDS = range(12)
HEAD = "traj_id,flight_id,t,lat,lon,alt\n"


def rules(clog):
    return clog.table.groupby("rule").rows.sum().to_dict()


def _flights(rng, n_flights=3, n=40):
    parts = [make_traj(n, f"f{k}", lat0=36 + k, v_north=float(rng.uniform(5, 30)), alt=float(rng.uniform(50, 300)))
             for k in range(n_flights)]
    return pd.concat(parts, ignore_index=True)


def _accounted(df, out, clog):
    """Every input row is either in the output or in a dropping rule's count."""
    dropped = clog.table[~clog.table.rule.isin(["gap", "segment"])].rows.sum()
    assert len(out) + dropped == len(df)
    assert np.isfinite(out[["t", "lat", "lon", "alt"]].to_numpy()).all()


@pytest.mark.parametrize("seed", SEEDS)
def test_random_non_finite_values_are_logged(seed):
    rng = np.random.default_rng(seed)
    df = _flights(rng)
    k = rng.integers(1, 8)
    rows, cols = rng.choice(len(df), k, replace=False), rng.choice(["t", "lat", "lon", "alt"], k)
    values = rng.choice([np.inf, -np.inf, np.nan], k)
    for r, c, v in zip(rows, cols, values):
        df.loc[r, c] = v
    out, clog = cleaning.clean(df, CFG)
    got = rules(clog)
    assert got.get("non_finite", 0) == int(np.isinf(values).sum())
    assert got.get("missing", 0) == int(np.isnan(values).sum())
    _accounted(df, out, clog)


@pytest.mark.parametrize("seed", SEEDS)
def test_random_spoofed_segments_are_dropped(seed):
    """A run of random length (1-60 reports) moved 2-800 km: dropped as spike/spoof, the rest kept."""
    rng = np.random.default_rng(seed)
    n = 150
    df = make_traj(n, "f", v_north=float(rng.uniform(5, 40)))
    length = int(rng.integers(1, 61))
    start = int(rng.integers(0, n - length))
    offset_m = float(rng.uniform(2_000, 800_000))
    angle = rng.uniform(0, 2 * np.pi)
    df.loc[start:start + length - 1, "lat"] += offset_m * np.cos(angle) / 111_000
    df.loc[start:start + length - 1, "lon"] += offset_m * np.sin(angle) / 90_000
    out, clog = cleaning.clean(df, CFG)
    got = rules(clog)
    assert got.get("spike", 0) + got.get("spoof", 0) == length, got
    assert len(out) == n - length - got.get("too_short", 0)
    truth = make_traj(n, "f", v_north=0)            # same lat0/lon0: kept points are near the true track
    assert (out.lon - truth.lon.iloc[0]).abs().max() < 0.01
    _accounted(df, out, clog)


@pytest.mark.parametrize("seed", SEEDS)
def test_shuffled_rows_only_drop_logged_reports(seed):
    rng = np.random.default_rng(seed)
    df = _flights(rng)
    df = df.iloc[rng.permutation(len(df))].reset_index(drop=True)
    out, clog = cleaning.clean(df, CFG)
    _accounted(df, out, clog)
    assert out.groupby("traj_id").t.diff().dropna().gt(0).all()


def _write(tmp_path, df, name="in.csv"):
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


@pytest.mark.parametrize("seed", SEEDS)
def test_numeric_looking_ids_stay_distinct(tmp_path, seed):
    rng = np.random.default_rng(seed)
    pool = ["007", "7", "7.0", "1e3", "1000", "0x1F", "00", "-0", "inf", "NaN1", " 8", "True"]
    ids = list(rng.choice(pool, 4, replace=False))
    df = pd.concat([make_traj(6, i) for i in ids], ignore_index=True).drop(columns="traj_id")
    back = sources.read_csv(_write(tmp_path, df))
    assert sorted(back.flight_id.unique()) == sorted(ids)
    assert back.groupby("flight_id").size().eq(6).all()


@pytest.mark.parametrize("seed", SEEDS)
def test_duplicate_columns_name_both_positions(tmp_path, seed):
    rng = np.random.default_rng(seed)
    cols = ["traj_id", "flight_id", "t", "lat", "lon", "alt"]
    dup = str(rng.choice(cols))
    at = int(rng.integers(0, len(cols) + 1))
    header = cols[:at] + [dup] + cols[at:]
    p = tmp_path / "dup.csv"
    p.write_text(",".join(header) + "\n" + ",".join(["1"] * len(header)) + "\n")
    first, second = [i + 1 for i, c in enumerate(header) if c == dup]
    with pytest.raises(DataError, match=f"columns {first} and {second}") as err:
        sources.read_csv(p)
    assert str(p) in str(err.value)


@pytest.mark.parametrize("seed", SEEDS)
def test_bad_cells_name_the_file_line(tmp_path, seed):
    rng = np.random.default_rng(seed)
    df = make_traj(int(rng.integers(3, 30))).astype(object)
    r, c = int(rng.integers(0, len(df))), str(rng.choice(["t", "lat", "lon", "alt", "traj_id"]))
    df.loc[r, c] = "" if c == "traj_id" else rng.choice(["north", "1,5", "--", "12a"])
    p = _write(tmp_path, df)
    with pytest.raises(DataError) as err:
        sources.read_csv(p)
    assert err.value.line == r + 2 and str(p) in str(err.value)
    assert f"column '{c}'" in str(err.value)


def _binary(p, rng):
    p.write_bytes(rng.integers(0, 256, int(rng.integers(10, 3000))).astype(np.uint8).tobytes() + b"\0")


def _gz(p, rng):
    p.write_bytes(gzip.compress((HEAD + "a,a,0,47,8,100\n").encode()))


def _latin1(p, rng):
    p.write_bytes((HEAD + "a,a,0,47,8,100\n" + "Z\xfcrich,a,2,47,8,100\n").encode("latin-1"))


def _folder(p, rng):
    p.mkdir()


def _missing(p, rng):
    pass


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("make", [_binary, _gz, _latin1, _folder, _missing])
def test_unreadable_inputs_are_data_errors(tmp_path, make, seed):
    p = tmp_path / "data.csv"
    make(p, np.random.default_rng(seed))
    with pytest.raises(DataError) as err:
        sources.read_csv(p)
    assert str(p) in str(err.value)


@pytest.mark.parametrize("seed", SEEDS)
def test_random_bytes_never_escape_as_another_exception(tmp_path, seed):
    """Random mutations of a valid file: it reads, or it is a DataError naming the file."""
    rng = np.random.default_rng(seed)
    good = make_traj(10).to_csv(index=False).encode()
    raw = bytearray(good)
    for _ in range(int(rng.integers(1, 6))):
        raw[int(rng.integers(0, len(raw)))] = int(rng.choice([0x2C, 0x0A, 0x22, 0x41, 0x2D, 0x30, 0xE9]))
    p = tmp_path / "mut.csv"
    p.write_bytes(bytes(raw))
    try:
        df = sources.read_csv(p)
    except DataError as err:
        assert str(p) in str(err)
    else:
        cleaning.clean(df, CFG)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("ck") / "lstm"
    return checkpoints.save(models.build("lstm", 1, seeds=[0], window=8), path, seeds=[0])


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("which", [".pt", ".json"])
def test_truncated_or_garbled_checkpoints(tmp_path, checkpoint, which, seed):
    rng = np.random.default_rng(seed)
    for suffix in (".pt", ".json"):
        (tmp_path / f"lstm{suffix}").write_bytes(checkpoint.with_suffix(suffix).read_bytes())
    target = tmp_path / f"lstm{which}"
    raw = bytearray(target.read_bytes())
    if rng.random() < 0.5:
        raw = raw[: int(rng.integers(0, len(raw)))]
    else:
        at = int(rng.integers(0, len(raw)))
        raw[at:at + int(rng.integers(1, 64))] = rng.integers(0, 256, 64).astype(np.uint8).tobytes()[:1]
    target.write_bytes(bytes(raw))
    try:
        checkpoints.load(tmp_path / "lstm")
    except CheckpointError as err:
        assert "lstm" in str(err)
    else:   # a mutation that leaves the JSON meaningfully identical (whitespace) may still load
        assert which == ".json"


@pytest.mark.parametrize("seed", SEEDS)
def test_json_edits_are_clean_errors(tmp_path, checkpoint, seed):
    rng = np.random.default_rng(seed)
    cfg = json.loads(checkpoint.with_suffix(".json").read_text())
    key = str(rng.choice(checkpoints.ARCH_KEYS))
    bad = [None, -1, 0, "x", 3.5, [1], True, cfg[key] + 1 if key in ("hidden", "n_copies") else None]
    cfg[key] = bad[int(rng.integers(len(bad)))] if key != "arch" else "nope"
    if rng.random() < 0.3:
        del cfg[key]
    (tmp_path / "lstm.json").write_text(json.dumps(cfg))
    (tmp_path / "lstm.pt").write_bytes(checkpoint.read_bytes())
    with pytest.raises(CheckpointError):
        checkpoints.load(tmp_path / "lstm")


def test_weights_that_are_not_a_state_dict(tmp_path):
    p = tmp_path / "w.pt"
    torch.save([1, 2, 3], p)
    (tmp_path / "w.json").write_text(json.dumps({"arch": "lstm", "n_copies": 1, "window": 8, "horizon": 2,
                                                     "n_features": 3, "hidden": 16}))
    with pytest.raises(CheckpointError, match="state_dict"):
        checkpoints.load(p)


def test_a_semicolon_separated_file_is_named_as_such(tmp_path):
    f = tmp_path / "excel.csv"
    f.write_text("flight_id;t;lat;lon;alt\nA;0;47,1;8,2;500\nA;2;47,2;8,3;510\n")
    with pytest.raises(DataError, match="semicolon-separated"):
        sources.read_csv(f)
