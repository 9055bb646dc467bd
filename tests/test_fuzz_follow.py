"""A careless user of ``follow``, ``sbs``, ``simulate`` and ``evaluate``: an output given the name of an
input, settings files that are not ours, folders yet to be made, odd line ends and first lines. Each
is a clean error (one line, an exit status, the input untouched) or a counted drop, never a traceback."""
import json

import numpy as np
import pandas as pd
import pytest

from rlstm_utils.cli import main
from rlstm_utils.core.errors import ConfigError
from rlstm_utils.data import hints
from rlstm_utils.encounters import scenario
from rlstm_utils.feeds import feed, sbs


@pytest.fixture(scope="module")
def enc(tmp_path_factory):
    """A small encounter scenario as a tidy CSV and as SBS text."""
    root = tmp_path_factory.mktemp("careless")
    df, _ = scenario.encounters(seed=3, n_pairs=2, n_distractors=2)
    df.to_csv(root / "enc.csv", index=False)
    sbs.write_sbs(df, root / "enc.sbs")
    return {"root": root, "df": df, "csv": root / "enc.csv", "sbs": root / "enc.sbs"}


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    return code, out


def _copy(src, dst):
    dst.write_bytes(src.read_bytes())
    return dst


@pytest.mark.parametrize("argv, clash", [
    (("follow", "--replay", "{in}", "--alerts", "{in}", "--level", 0), "--alerts"),
    (("follow", "--replay", "{in}", "--status", "{in}", "--level", 0), "--status"),
    (("follow", "--replay", "{in}", "--calibration", "{in}", "--level", 0.5), "--calibration"),
    (("follow", "--replay", "{in}", "--alerts", "{x}", "--status", "{x}", "--level", 0), "--status"),
    (("sbs", "--data", "{csv}", "--out", "{csv}"), "--out"),
    (("simulate", "--out", "{x}", "--sbs", "{x}", "--n-trajectories", 1), "--sbs"),
])
def test_an_output_named_like_an_input_is_refused_and_the_input_kept(enc, tmp_path, capsys, argv, clash):
    paths = {"{in}": _copy(enc["sbs"], tmp_path / "feed.sbs"), "{csv}": _copy(enc["csv"], tmp_path / "t.csv"),
             "{x}": tmp_path / "x.out"}
    before = {p: p.read_bytes() for k, p in paths.items() if k != "{x}"}
    code, out = _run(capsys, *[paths.get(a, a) if isinstance(a, str) else a for a in argv])
    assert code == 2 and clash in out.err and "overwritten" in out.err
    assert all(p.read_bytes() == b for p, b in before.items())
    assert not paths["{x}"].exists()


def test_evaluate_refuses_its_input_folder_as_out(enc, tmp_path, capsys):
    _copy(enc["csv"], tmp_path / "flights.csv")
    code, out = _run(capsys, "evaluate", "--data", tmp_path, "--out", tmp_path, "--models", "cv")
    assert code == 2 and "--out" in out.err and "--data" in out.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flights.csv"]


@pytest.mark.parametrize("change, message", [
    ({"horizontal": [-1e9, 5.0]}, "finite radii >= 0"),
    ({"horizontal": ["a", "b"]}, "finite radii >= 0"),
    ({"vertical": [1.0]}, "1 radii for 2 lags"),
    ({"lags": [4.0, 2.0]}, "increasing"),
    ({"level": "high"}, "'level'"),
])
def test_radii_that_would_silence_or_break_alerts_are_an_error(enc, tmp_path, capsys, change, message):
    path = tmp_path / "radius.json"
    path.write_text(json.dumps({"lags": [2.0, 4.0], "horizontal": [10.0, 20.0], "vertical": [3.0, 5.0],
                                "level": 0.5, "predictor": "cv", **change}))
    before = path.read_bytes()
    code, out = _run(capsys, "follow", "--replay", enc["sbs"], "--calibration", path, "--probe", "radius",
                     "--level", 0.5)
    assert code == 2 and message in out.err and str(path) in out.err
    assert path.read_bytes() == before


@pytest.mark.parametrize("content, message", [
    (b"{}", "were not fitted for it"),
    (b"flight_id,t\n", "not JSON"),
    (b'{"cv": {"params": {"bogus": 1}, "horizon": 2}}', "expected ['m']"),
    (b'{"cv": {"params": {"m": "three"}, "horizon": 2}}', "finite numbers"),
    (b'{"cv": {"params": {"m": 3}, "horizon": 0}}', "'horizon'"),
    (b'{"cv": 5}', "'horizon' and 'params'"),
    (b"[1, 2]", "not a JSON object"),
    (b"\xff\xfe", "cannot be read"),
])
def test_motion_params_that_are_not_ours_are_one_line(enc, tmp_path, capsys, content, message):
    path = tmp_path / "physics.json"
    path.write_bytes(content)
    code, out = _run(capsys, "follow", "--replay", enc["sbs"], "--motion-params", path, "--predictor", "cv",
                     "--level", 0)
    assert code == 3 and message in out.err and str(path) in out.err


def test_outputs_in_folders_yet_to_be_made(enc, tmp_path, capsys):
    alerts, status, out_sbs = tmp_path / "a" / "alerts.jsonl", tmp_path / "b" / "c" / "s.json", tmp_path / "d" / "o.sbs"
    code, _ = _run(capsys, "follow", "--replay", enc["sbs"], "--alerts", alerts, "--status", status, "--level", 0)
    assert code == 0 and alerts.exists() and json.loads(status.read_text())["reports"] > 0
    assert _run(capsys, "sbs", "--data", enc["csv"], "--out", out_sbs)[0] == 0
    assert out_sbs.read_bytes() == enc["sbs"].read_bytes()


def test_status_dash_is_stdout(enc, capsys):
    code, out = _run(capsys, "follow", "--replay", enc["sbs"], "--status", "-", "--level", 0)
    assert code == 0 and json.loads(out.out)["reports"] > 0


@pytest.mark.parametrize("text, address", [("host", ("host", 30003)), ("10.0.0.2:30005", ("10.0.0.2", 30005)),
                                           ("[::1]:30004", ("::1", 30004)), ("::1", ("::1", 30003)),
                                           ("[fe80::1]", ("fe80::1", 30003))])
def test_sbs_addresses(text, address):
    assert feed.parse_hostport(text) == address


@pytest.mark.parametrize("text", ["127.0.0.1:notaport", "host:0", "host:70000", "[::1]:x"])
def test_a_bad_port_is_refused_before_any_work(text, capsys):
    with pytest.raises(ConfigError, match="port"):
        feed.parse_hostport(text)
    code, out = _run(capsys, "follow", "--sbs", text, "--level", 0)
    assert code == 2 and "port" in out.err


def _reports(capsys, path):
    code, out = _run(capsys, "follow", "--replay", path, "--status", "-", "--level", 0)
    assert code == 0
    summary = json.loads(out.out)
    return summary["reports"], summary["skipped"]


@pytest.mark.parametrize("mangle, skipped", [
    (lambda b: b[29:], {"not_sbs": 1}),                         # a capture that starts mid-line
    (lambda b: b"\xef\xbb\xbf" + b, {}),                         # a byte-order mark
    (lambda b: b"# recorded at the roof\n" + b, {"not_sbs": 1}),  # a comment line
    (lambda b: b.replace(b"\r\n", b"\r"), {}),                   # old Mac line ends
    (lambda b: b.replace(b"\r\n", b"\n"), {}),                   # Unix line ends
])
def test_sbs_files_a_receiver_or_a_user_might_write(enc, tmp_path, capsys, mangle, skipped):
    n, none = _reports(capsys, enc["sbs"])
    path = tmp_path / "feed.sbs"
    path.write_bytes(mangle(enc["sbs"].read_bytes()))
    got, counts = _reports(capsys, path)
    assert none == {} and counts == skipped and got == n       # the lost first line is a callsign, no report


def test_sbs_writer_leaves_out_and_counts_rows_it_cannot_carry(tmp_path, capsys, caplog):
    path = tmp_path / "bad.csv"
    path.write_text("flight_id,t,lat,lon,alt\na,,36,120,50\na,2,36,120,50\na,3,95,120,50\na,4,36,240,50\n"
                    "a,5,36.1,120,50\n")
    code, out = _run(capsys, "sbs", "--data", path, "--out", tmp_path / "o.sbs")
    assert code == 0 and "left out 3 of 5 rows" in caplog.text
    assert sum(line.startswith("MSG,3") for line in (tmp_path / "o.sbs").read_text().splitlines()) == 2


def test_a_file_not_in_received_order_gets_a_hint_to_sort_it(enc):
    shuffled = enc["df"].sample(frac=1, random_state=1)
    assert any("sort it by traj_id" in h for h in hints.unit_hints(shuffled, warn=False))
    assert not any("sort" in h for h in hints.unit_hints(enc["df"], warn=False))
    interleaved = enc["df"].sort_values("t", kind="stable")        # trajectories interleaved, each in order
    assert not any("sort" in h for h in hints.unit_hints(interleaved, warn=False))


def test_a_folder_holding_a_file_that_is_not_utf8(tmp_path, capsys):
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "f.csv").write_bytes(b"flight_id,t,lat,lon,alt\nsim-\xe9,1,36,120,50\n")
    code, out = _run(capsys, "evaluate", "--data", folder, "--out", tmp_path / "out", "--models", "cv")
    assert code == 2 and "not UTF-8" in out.err and "line 2" in out.err


def test_a_csv_replay_in_milliseconds_with_time_unit(enc, tmp_path, capsys):
    ms = enc["df"].assign(t=enc["df"].t * 1000.0)
    ms.to_csv(tmp_path / "ms.csv", index=False)
    assert _reports(capsys, enc["csv"]) == _reports_unit(capsys, tmp_path / "ms.csv", "ms")
    assert np.isfinite(pd.read_csv(tmp_path / "ms.csv").t).all()


def _reports_unit(capsys, path, unit):
    code, out = _run(capsys, "follow", "--replay", path, "--status", "-", "--level", 0, "--time-unit", unit)
    assert code == 0
    summary = json.loads(out.out)
    return summary["reports"], summary["skipped"]


@pytest.mark.parametrize("text, message", [
    (b"\n\nflight_id,t,lat,lon,alt\na,1,36,120,50\na,x,36,120,50\n", "column 't', line 5"),   # blank lines first
    (b"flight_id;t;lat;lon;alt\na;1;36;120;50\n", "separated by semicolons"),
    (b"flight_id,t,lat,lon,alt\na,2024-01-01T00:00:00Z,36,120,50\n", "--time-unit datetime"),
    (b"flight_id,t,lat,lon,alt\na,1,36,120,1e400\n", "beyond the float range"),
    (b"flight_id,t,lat,lon\na,1,36,120\n", "['alt']; found ['flight_id', 't', 'lat', 'lon'] "),   # the file's own
])
def test_careless_csv_errors_say_what_to_do(tmp_path, capsys, text, message):
    path = tmp_path / "mine.csv"
    path.write_bytes(text)
    code, out = _run(capsys, "evaluate", "--data", path, "--out", tmp_path / "out", "--models", "cv")
    assert code == 2 and message in out.err and str(path) in out.err


def test_a_new_out_folder_gets_the_umask_mode_not_mkdtemps(enc, tmp_path, capsys):
    code, _ = _run(capsys, "evaluate", "--data", enc["csv"], "--out", tmp_path / "new", "--models", "cv")
    (tmp_path / "made").mkdir()
    assert code == 0 and (tmp_path / "new").stat().st_mode == (tmp_path / "made").stat().st_mode
