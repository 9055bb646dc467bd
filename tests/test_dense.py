"""Dense traffic stays within memory: the probe finds and evaluates its candidate pairs a bounded chunk at a
time, and the alerts are those of one pass over all of them (a chunk of 3 pairs forced here)."""
import nodefeed
import numpy as np
import pytest

from rlstm_utils.surveillance import service as service_module


@pytest.mark.parametrize("probe", ["probability", "radius"])
def test_a_small_pair_chunk_raises_the_alerts_of_one_pass(probe):
    s = nodefeed.service(probe)
    s.pair_chunk = 3
    for rec in nodefeed.records():
        s.step(rec)
    s.finish()
    assert s.stats["probed_pairs"] > 100                           # many chunks were probed
    assert nodefeed.canon(list(s.alerts.written)) == nodefeed.canon(nodefeed.single(probe))


def test_chunks_join_to_one_call():
    pairs = np.arange(20).reshape(10, 2)
    out = service_module._in_chunks(lambda pc: {"a": pc[:, 0] * 2, "b": pc.sum(1)}, pairs, 3)
    assert out["a"].tolist() == (pairs[:, 0] * 2).tolist() and out["b"].tolist() == pairs.sum(1).tolist()
    empty = service_module._in_chunks(lambda pc: {"a": pc[:, 0]}, pairs[:0], 3)
    assert empty["a"].shape == (0,)


def _brute(xy, reach):
    i, j = np.triu_indices(len(xy), 1)
    d = np.hypot(*(xy[i] - xy[j]).T)
    keep = d < reach[i] + reach[j]
    return {(int(a), int(b)) for a, b in zip(i[keep], j[keep])}


@pytest.mark.parametrize("spread", ["even", "one wide", "classes", "same spot"])
def test_candidates_a_block_at_a_time_are_the_pairs_within_reach(spread):
    """Every pair within the sum of its reaches, each once, however the reaches spread over their classes and
    however small the chunk (a block of tracks at a time): checked against all n (n - 1) / 2 distances."""
    from rlstm_utils.surveillance.conflicts import candidate_chunks, candidate_pairs

    rng = np.random.default_rng(1)
    xy, reach = rng.uniform(0, 1000, (300, 2)), rng.uniform(20, 120, 300)
    if spread == "one wide":
        reach[7] = 5000.0                                          # one track reaches everyone
    elif spread == "classes":
        reach = 10.0 * 2.0 ** rng.integers(0, 6, 300) * rng.uniform(1, 2, 300)
    elif spread == "same spot":
        xy[:40] = xy[0]                                            # hovering UAVs reported at one point
    want = _brute(xy, reach)
    assert {tuple(p) for p in candidate_pairs(xy, reach).tolist()} == want
    parts = list(candidate_chunks(xy, reach, chunk=500))
    got = [tuple(p) for part in parts for p in part.tolist()]
    assert len(parts) > 1 and all(len(p) <= 500 for p in parts)
    assert len(got) == len(set(got)) and set(got) == want


def _crowd(path, n=30, seconds=60):
    """``n`` UAVs hovering 5 m apart in one cell, reporting every 2 s, all but 8 of them from second 30 on: every
    pair within reach of a conflict."""
    import pandas as pd

    from rlstm_utils.feeds import sbs

    rows = [dict(traj_id=f"u{k}", flight_id=f"u{k}", t=1.767e9 + t + k * 0.01, lat=36.0 + k * 5 / 111_000,
                 lon=120.0, alt=100.0) for t in range(0, seconds, 2) for k in range(n) if k < 8 or t >= 30]
    sbs.write_sbs(pd.DataFrame(rows), path)
    return path


def test_traffic_denser_than_the_service_holds_is_refused_in_one_line_its_alerts_closed(tmp_path, capsys, monkeypatch):
    """Past ``max_kept`` pairs within reach of a conflict in one batch (forced to 50 here: 8 UAVs 5 m apart keep 28,
    then 30 keep 435) follow stops with one line naming the density it holds, exit 2, after closing its open alerts
    and writing its status -- not an allocation error minutes later (5,000 UAVs in one cell peaked at 1,344 MB)."""
    import json

    from rlstm_utils.cli import main

    feed = _crowd(tmp_path / "crowd.sbs")
    monkeypatch.setattr(service_module.Service, "max_kept", 50)
    alerts, status = tmp_path / "alerts.jsonl", tmp_path / "status.json"
    code = main(["follow", "--replay", str(feed), "--probe", "radius", "--alerts", str(alerts), "--status",
                 str(status), "--status-every", "0"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert "traffic denser than the service holds" in err and "it holds 50" in err and "1 cell of 2000 m" in err
    records = [json.loads(line) for line in alerts.read_text().splitlines()]
    opened = {r["id"] for r in records if r["state"] == "new"}
    closed = {r["id"] for r in records if r["state"] == "closed"}
    assert opened and opened == closed and {r["reason"] for r in records if r["state"] == "closed"} == {"capacity"}
    assert json.loads(status.read_text())["reason"] == "capacity"
