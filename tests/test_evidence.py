"""The out-of-distribution evidence: BlueSky's scenario writer and reader, its detector as a peer, the
bootstrap, the paired test, the reliability table and the results log."""
import numpy as np
import pandas as pd
import pytest

from rlstm_utils.evidence import bluesky_set, bluesky_sim, peer, results_log, stats
from rlstm_utils.feeds import sbs


def test_bluesky_flies_a_written_scenario_where_hand_computation_puts_it(tmp_path):
    """A drone due east at 10 m/s from the centre, a second one due north 5 s later, climbing at 2 m/s from 30 s:
    BlueSky's states where straight flight puts them (its airspeed is calibrated: at 20-60 m true airspeed
    is within 0.5 % of it), each created and deleted on time."""
    east = bluesky_sim.Flight("E1", "M600", 0.0, (0.0, 0.0, 20.0), 90.0, 10.0, duration_s=40.0)
    north = bluesky_sim.Flight("N1", "M600", 5.0, (0.0, -500.0, 20.0), 0.0, 8.0,
                               orders=((25.0, "ALT", (60.0, 2.0)),), duration_s=60.0)
    path = bluesky_sim.write([east, north], tmp_path / "two.scn")
    text = path.read_text()
    assert "00:00:05.00>CRE N1 M600" in text and "00:00:30.00>ALT N1 196.9 394" in text
    df = bluesky_sim.fly(path, 70.0)
    e = df[df.ident == "E1"].set_index("t")
    n = df[df.ident == "N1"].set_index("t")
    assert e.index.min() == pytest.approx(0.2) and e.index.max() == pytest.approx(40.0, abs=0.21)
    assert n.index.min() == pytest.approx(5.2, abs=0.01) and n.index.max() == pytest.approx(65.0, abs=0.21)
    for t in (10.0, 20.0, 30.0):
        assert e.loc[t, "x"] == pytest.approx(10.0 * t, rel=0.005) and abs(e.loc[t, "y"]) < 0.5
        assert e.loc[t, "z"] == pytest.approx(20.0, abs=0.01)
    assert n.loc[25.0, "y"] == pytest.approx(-500.0 + 8.0 * 20.0, rel=0.01) and abs(n.loc[25.0, "x"]) < 0.5
    assert n.loc[40.0, "z"] == pytest.approx(20.0 + 2.0 * 10.0, abs=1.0)     # 2 m/s since 30 s, less its spin-up
    assert n.loc[60.0, "z"] == pytest.approx(60.0, abs=0.05)     # levelled off at 60 m (written to 0.1 ft)


def test_bluesky_refuses_a_type_it_has_no_model_of(tmp_path):
    path = bluesky_sim.write([bluesky_sim.Flight("X1", "C172", 0.0, (0.0, 0.0, 100.0), 90.0, 30.0)], tmp_path / "x.scn")
    with pytest.raises(RuntimeError, match="no performance model of 'C172'"):
        bluesky_sim.fly(path, 2.0)


def test_a_bluesky_set_is_the_same_for_the_same_seed_and_says_what_happened():
    short = bluesky_set.BlueSkySetConfig(duration_s=120.0, moment_s=(50.0, 80.0), lead_s=10.0, wave_gap_s=10.0)
    paths = {}
    df, truth = bluesky_set.draw(3, 17, short, paths=paths)
    again, truth_again = bluesky_set.draw(3, 17, short)
    pd.testing.assert_frame_equal(df, again)
    pd.testing.assert_frame_equal(truth, truth_again)
    assert len(truth) == 3 and set(truth.planned) <= set(bluesky_set.KINDS)
    assert {"speed_ms", "track_deg", "vrate_ms", "actype", "encounter"} <= set(df.columns)
    for r in truth.itertuples():         # the truth is the closest approach of the flown (second-pass) paths
        (ta, pa), (tb, pb) = paths[f"B17-{r.encounter:04d}A"], paths[f"B17-{r.encounter:04d}B"]
        common, ia, ib = np.intersect1d(np.round(ta, 1), np.round(tb, 1), return_indices=True)
        h = np.hypot(*(pa[ia, :2] - pb[ib, :2]).T)
        v = np.abs(pa[ia, 2] - pb[ib, 2])
        assert r.los == bool(((h < 50) & (v < 15)).any())


def _feed(tmp_path, flights):
    """An SBS feed of straight flights: (name, east, north, ve, vn) at 100 m, a report each second for 60 s."""
    t = np.arange(0.0, 60.0, 1.0)
    rows = []
    for name, x, y, ve, vn in flights:
        from rlstm_utils.data import geo
        from rlstm_utils.data.simulate import CENTRE
        lat, lon, _ = geo.enu_to_geodetic(x + ve * t, y + vn * t, 0.0, *CENTRE)
        rows.append(pd.DataFrame({"traj_id": name, "flight_id": name, "t": t, "lat": lat, "lon": lon, "alt": 100.0,
                                  "speed_ms": np.hypot(ve, vn), "track_deg": np.degrees(np.arctan2(ve, vn)) % 360,
                                  "vrate_ms": 0.0}))
    path = tmp_path / "feed.sbs"
    sbs.write_sbs(pd.concat(rows, ignore_index=True), path)
    return path, sbs.hex_idents([f[0] for f in flights])


def test_bluesky_detector_alerts_a_head_on_pair_when_its_loss_comes_within_the_look_ahead(tmp_path):
    """Head on, 1,000 m apart, closing at 20 m/s: the 50 m zone is entered at (1000 - 50) / 20 = 47.5 s, so with a
    30 s look-ahead the pair is first in conflict at 17.5 s -- the cycle at 18 s; two drones flying side by
    side 300 m apart never alert."""
    path, ids = _feed(tmp_path, [("west", -500.0, 0.0, 10.0, 0.0), ("east", 500.0, 0.0, -10.0, 0.0),
                                 ("p1", 0.0, 5000.0, 10.0, 0.0), ("p2", 0.0, 5300.0, 10.0, 0.0)])
    records, timing = peer.detect(path)
    new = [r for r in records if r["state"] == "new"]
    assert [tuple(sorted((r["a"], r["b"]))) for r in new] == [tuple(sorted((ids["west"], ids["east"])))]
    t_new = pd.Timestamp(new[0]["t"]).timestamp() - sbs.DEFAULT_BASE.timestamp()
    assert t_new == pytest.approx(18.0)
    assert timing["max_aircraft"] == 4 and timing["cycles"] > 50


def _per(failed, incorrect=None, los=None):
    n = len(failed)
    return pd.DataFrame({"encounter": np.arange(n), "los": np.ones(n, bool) if los is None else los,
                         "failed": failed, "incorrect": np.zeros(n, int) if incorrect is None else incorrect}
                        ).set_index("encounter")


def test_the_bootstrap_gives_the_binomial_interval_and_a_degenerate_one_where_nothing_varies():
    n = 400
    half = np.arange(n) % 2
    out = stats.bootstrap({"kf": _per(half), "same": _per(half.copy()), "all": _per(np.ones(n, int))},
                          n=4000, seed=1).set_index("detector")
    sd = np.sqrt(n * 0.25)                                   # binomial(400, 0.5): 200 +- 1.96 * 10
    assert out.loc["kf", "failed"] == 200
    assert out.loc["kf", "failed_lo"] == pytest.approx(200 - 1.96 * sd, abs=3)
    assert out.loc["kf", "failed_hi"] == pytest.approx(200 + 1.96 * sd, abs=3)
    assert (out.loc["all", "failed_lo"], out.loc["all", "failed_hi"]) == (n, n)
    assert (out.loc["same", "vs_ref_lo"], out.loc["same", "vs_ref_hi"]) == (1.0, 1.0)   # paired: the same draws
    with pytest.raises(ValueError, match="other encounters"):
        stats.bootstrap({"kf": _per(half), "short": _per(half[:10])})


def test_mcnemar_counts_the_discordant_losses_and_gives_the_exact_binomial_p():
    a = _per(np.array([0] * 6 + [1] * 4 + [0] * 10))
    b = _per(np.array([1] * 6 + [1] * 4 + [0] * 10))
    assert stats.mcnemar(a, b) == {"only_a": 0, "only_b": 6, "p_value": pytest.approx(2 / 64)}
    assert stats.mcnemar(a, a)["p_value"] == 1.0


def test_reliability_of_calibrated_probabilities_and_the_brier_score_of_a_constant_one():
    rng = np.random.default_rng(0)
    p = rng.choice([0.005, 0.05, 0.5], 30_000)
    table, _ = stats.reliability(pd.DataFrame({"p": p, "outcome": rng.random(len(p)) < p}))
    assert np.allclose(table.frequency, table.p, atol=0.02) and table.n.sum() == len(p)
    outcome = np.r_[np.ones(200, bool), np.zeros(800, bool)]
    _, brier = stats.reliability(pd.DataFrame({"p": 0.2, "outcome": outcome}))
    assert brier == pytest.approx(0.16)


def test_the_results_log_refuses_to_score_a_test_set_twice_with_the_same_detector(tmp_path):
    log = tmp_path / "log.jsonl"
    assert results_log.check_unscored(log, "bluesky-4001", {"kf": "k1"}) is False
    results_log.append(log, [{"set": "bluesky-4001", "detector": "kf", "detector_key": "k1", "failed": 3}])
    with pytest.raises(results_log.AlreadyScored, match="already scored with kf"):
        results_log.check_unscored(log, "bluesky-4001", {"kf": "k1", "cv": "c1"})
    assert results_log.check_unscored(log, "bluesky-4001", {"kf": "k2"}) is False       # a changed detector
    assert results_log.check_unscored(log, "bluesky-4001", {"kf": "k1"}, again=True) is True
    log.write_text(log.read_text() + "{not json\n")
    with pytest.raises(ValueError, match="line 2, column 2"):
        results_log.lines(log)


def test_held_out_families_never_reach_the_training_or_validation_ranges_or_seeds(monkeypatch):
    from dataclasses import replace

    from rlstm_utils.evidence import families

    assert families.problems() == []
    monkeypatch.setitem(families.FAMILIES, "sparse", replace(families.BASE, interval_s=(4.0, 8.0)))
    monkeypatch.setitem(families.SEEDS, "noisy", 2001)
    found = families.problems()
    assert any("sparse: interval_s 4.0-8.0 overlaps the training range 1.0-5.0" in p for p in found)
    assert any("noisy: seed 2001" in p for p in found)


def test_a_held_out_pattern_never_reaches_training_or_validation_and_fills_the_test_set(tmp_path):
    from rlstm_utils.encounters import lookahead_training as lt
    from rlstm_utils.evidence import leave_out

    flights = lt.encounter_flights((1000,), 12, exclude=("survey",))
    assert len(flights) and "survey" not in set(flights.mission)
    assert "exclude_patterns" not in lt.Protocol().to_dict()           # the shipped weights' key is unchanged
    assert leave_out.protocol("survey").to_dict()["exclude_patterns"] == ("survey",)
    assert lt.cache_key(leave_out.protocol("survey")) != lt.cache_key(lt.Protocol())
    [(_, val)] = leave_out.validation_feeds(12, tmp_path)[:1]
    assert len(val) and not ((val.pattern_a == "survey") | (val.pattern_b == "survey")).any()
    [(path, test)] = leave_out.test_feeds(12, tmp_path)
    assert len(test) and ((test.pattern_a == "survey") | (test.pattern_b == "survey")).all()
    fed = {r.hex for r in sbs.parse(path.read_text().splitlines()) if isinstance(r, sbs.Position)}
    assert fed == set(test.a_hex) | set(test.b_hex)                     # the feed holds those encounters only
    with pytest.raises(ValueError, match="unknown pattern 'zigzag'"):
        leave_out.protocol("zigzag")


def test_a_tuned_spread_replaces_the_one_follow_calibrates_and_wider_means_more_probable(tmp_path):
    """operating.record's ``spread``: with the Kalman filter's spread factors doubled the probe keeps every pair it
    kept before (a wider Gaussian reaches the minima from further away) and gives other probabilities."""
    from rlstm_utils.encounters import generator, operating
    from rlstm_utils.surveillance import calibration, predict
    from rlstm_utils.surveillance.uncertainty import Spread

    df, _ = generator.draw(3, 7)
    path = tmp_path / "three.sbs"
    sbs.write_sbs(df, path)
    base = calibration.spread_for(predict.motion("kf"))
    wide = Spread(base.lags, tuple(2 * v for v in base.horizontal), tuple(2 * v for v in base.vertical), base.level,
                  base.predictor)
    peaks = []
    for spread in (None, wide):
        events, _, _ = operating.record(path, "kf", spread=spread)
        peak = {}
        for kind, _, found in events:
            for c in found if kind == "observe" else ():
                key = tuple(sorted((c["a"], c["b"])))
                peak[key] = max(peak.get(key, 0.0), c["probability"])
        peaks.append(peak)
    assert peaks[0] and set(peaks[0]) <= set(peaks[1])
    assert peaks[0] != peaks[1]                     # the spread given is the one used


def test_the_verdict_names_the_best_fair_detector_and_leaves_a_reference_out_of_the_contest():
    from rlstm_utils.evidence import study

    rows = []
    for det, failed, incorrect, p in (("kf", 40, 20, 1.0), ("net", 20, 18, 0.001), ("saw", 5, 10, 1e-9),
                                      ("cv", 60, 15, 0.01)):
        rows.append({"detector": det, "p_alert": 0.002, "encounters": 200, "losses": 100, "failed": failed,
                     "failed_lo": failed - 5, "failed_hi": failed + 5, "incorrect": incorrect,
                     "incorrect_lo": incorrect - 3, "incorrect_hi": incorrect + 3, "vs_ref": failed / 40,
                     "vs_ref_lo": failed / 45, "vs_ref_hi": failed / 35, "mcnemar_p": p,
                     "only_this_failed": 1, "only_kf_failed": 21})
    text = study.verdict(pd.DataFrame(rows), reference={"saw": "it saw the pattern"})
    assert "Fewest failures at no more incorrect alerts: **net**, 20 [15-25]" in text
    assert "Beside, not a contender: saw, it saw the pattern" in text and "saw fails" not in text
    assert "cv fails more than the Kalman filter beyond chance" in text and "(1 loss only it failed" in text
