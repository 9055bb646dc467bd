"""The encounter model (patterns, placement, truth) and the threshold sweep's replay of the alert book."""
import numpy as np
import pandas as pd
import pytest

from rlstm_utils.data import patterns
from rlstm_utils.encounters import generator as em
from rlstm_utils.encounters import operating, pattern_study
from rlstm_utils.feeds import sbs


@pytest.fixture(scope="module")
def drawn():
    paths = {}
    df, truth = em.draw(12, seed=7, paths=paths)
    return df, truth, paths


def test_seed_sets_are_disjoint():
    sets = [set(v) for v in em.SEEDS.values()]
    assert all(not (a & b) for i, a in enumerate(sets) for b in sets[i + 1:])


@pytest.mark.parametrize("vehicle", sorted(patterns.FOR_VEHICLE))
def test_each_pattern_flies_at_its_vehicle_speed(vehicle):
    rng = np.random.default_rng(0)
    for pattern in patterns.FOR_VEHICLE[vehicle]:
        speed = patterns.speed_for(rng, vehicle, pattern)
        ref = patterns.reference(rng, pattern, vehicle, speed, 120.0)
        v = np.linalg.norm(np.diff(ref, axis=0), axis=1) / patterns.DT
        assert ref.shape == (601, 3) and v.max() <= speed + 1e-6, pattern
        if pattern != "hover":
            assert v.mean() > 0.3 * speed, pattern          # it moves (hover holds for most of its time)
    with pytest.raises(ValueError, match="hover"):
        patterns.reference(rng, "hover", "fixed-wing", 20.0, 60.0)


def test_the_autopilot_follows_its_references():
    rng = np.random.default_rng(1)
    refs = np.stack([patterns.reference(rng, p, "multirotor", 8.0, 100.0) for p in ("orbit", "survey", "hover")])
    flown = patterns.fly(rng, refs, np.full(3, patterns.ACCEL["multirotor"]))
    err = np.linalg.norm(flown - refs, axis=2)
    assert err.mean() < 10 and err.max() < 60


def _brute_force(ta, pa, tb, pb, min_h=50.0, min_v=15.0):
    """Separation at every common 0.2 s instant, by a plain loop over one flight's instants."""
    start = None
    lost, severity = [], []
    for k, t in enumerate(ta):
        j = int(round((t - tb[0]) / patterns.DT))
        if 0 <= j < len(tb) and abs(tb[j] - t) < 1e-6:
            h = float(np.hypot(pa[k, 0] - pb[j, 0], pa[k, 1] - pb[j, 1]))
            v = abs(float(pa[k, 2] - pb[j, 2]))
            severity.append(max(h / min_h, v / min_v))
            if h < min_h and v < min_v:
                start = t if start is None else start
                lost.append(t)
    return start, (lost[-1] if lost else None), min(severity)


def test_truth_matches_a_brute_force_separation_check(drawn):
    _, truth, paths = drawn
    for r in truth.itertuples():
        start, end, severity = _brute_force(*paths[r.a], *paths[r.b])
        assert r.los == (start is not None)
        if r.los:
            assert r.los_start == pytest.approx(start) and r.los_end == pytest.approx(end)
        assert max(r.h_cpa_m / 50, r.v_cpa_m / 15) == pytest.approx(severity)


def test_conflicts_lose_separation_and_neighbours_stay_far(drawn):
    _, truth, _ = drawn
    assert set(truth.planned) >= {"conflict", "near", "neighbours"}
    assert truth.query("planned == 'conflict'").los.all()
    far = truth.query("planned == 'neighbours'")
    assert ((far.h_cpa_m > 250) | (far.v_cpa_m > 75)).all()       # never within 5x the minima


def test_every_flight_broadcasts_at_its_own_rate(drawn):
    df, truth, _ = drawn
    assert df.interval_s.between(1, 5).all() and df.interval_s.nunique() > 10
    assert set(df.encounter) == set(truth.encounter) and df.traj_id.nunique() == 2 * len(truth)
    assert em.draw(3, seed=7)[1].equals(em.draw(3, seed=7)[1])
    assert not em.draw(3, seed=8)[1].miss_h_m.equals(em.draw(3, seed=7)[1].miss_h_m)


def test_sites_too_close_are_refused():
    with pytest.raises(RuntimeError, match="too close"):
        em.draw(4, seed=1, model=em.EncounterModel(spacing_m=300.0, per_wave=4))


def test_replayed_thresholds_write_what_a_run_at_them_writes(drawn, tmp_path):
    df, truth, _ = drawn
    path = tmp_path / "enc.sbs"
    sbs.write_sbs(df, path)
    events, _, _ = operating.record(path, "cv")
    keys = ("t", "a", "b", "state", "id", "reason")
    for p_alert, p_clear in ((0.3, 0.01),):        # p_clear: a probability rounded to it is not at it
        _, direct, _ = operating.record(path, "cv", p_alert=p_alert, p_clear=p_clear)
        replayed = operating.replay(events, p_alert, p_clear)
        assert [tuple(r.get(k) for k in keys) for r in replayed] == [tuple(r.get(k) for k in keys) for r in direct]
        assert direct                                              # the comparison is of something
    assert {e[0] for e in events} == {"observe", "drop", "close_all"}
    assert operating.load_events(operating.save_events(events, tmp_path / "ev.parquet")) == events   # as recorded
    curve = operating.sweep([(events, truth)], grid=(0.001, 0.05, 0.5))
    assert curve.losses.iloc[0] == truth.los.sum()
    assert (np.diff(curve.incorrect) <= 0).all()                   # a higher threshold: no more nuisance
    both = operating.sweep([(events, truth)], grid=(0.001, 0.05, 0.5), t_req=(15.0, 25.0))   # one replay for both
    for t in (15.0, 25.0):
        one = operating.sweep([(events, truth)], grid=(0.001, 0.05, 0.5), t_req=t)
        pd.testing.assert_frame_equal(both[both.t_req_s == t].drop(columns="t_req_s").reset_index(drop=True), one)


def test_choose_takes_the_fewest_failures_within_the_nuisance_budget():
    curve = pd.DataFrame({"p_alert": [0.01, 0.02, 0.05, 0.1], "failed": [1, 2, 2, 5], "incorrect": [9, 4, 3, 0],
                          "incorrect_rate": [0.09, 0.04, 0.03, 0.0]})
    assert operating.choose(curve, incorrect_rate=0.04) == 0.05       # 2 failed either way: the higher one
    assert operating.choose(curve, incorrect_rate=0.0) == 0.1
    assert operating.choose(curve) == 0.01


def test_failures_are_compared_with_the_kalman_filters_at_the_same_required_warning():
    points = pd.DataFrame({"detector": ["kf", "kf", "lookahead", "lookahead"], "t_req_s": [15.0, 25.0, 15.0, 25.0],
                           "failed": [25, 47, 15, 30]})
    ratio = pattern_study.relative_to_kf(points).set_index(["detector", "t_req_s"]).failed_vs_kf
    assert ratio["kf", 25.0] == 1.0 and ratio["lookahead", 15.0] == 0.6 and ratio["lookahead", 25.0] == 30 / 47


def test_the_lowest_thresholds_replay_what_a_run_at_them_writes(drawn, tmp_path):
    """At 0.0015 (p_clear 0.000375, below the old recording floor of 0.001) an alert replayed from the recorded
    events closes when a run at those thresholds closes it, not when its probability falls under the floor."""
    df, _, _ = drawn
    path = tmp_path / "enc.sbs"
    sbs.write_sbs(df, path)
    events, _, _ = operating.record(path, "kf")
    _, direct, _ = operating.record(path, "kf", p_alert=0.0015, p_clear=0.0015 / operating.HYSTERESIS)
    keys = ("t", "a", "b", "state", "id", "reason")
    assert direct and [tuple(r.get(k) for k in keys) for r in operating.replay(events, 0.0015)] == \
        [tuple(r.get(k) for k in keys) for r in direct]
    with pytest.raises(ValueError, match="recorded at 0.00025"):
        operating.replay(events, 0.0002)


def test_the_radius_probe_runs_on_the_test_feeds_only(tmp_path, monkeypatch):
    sets = {"validation": [(tmp_path / "v.sbs", None)], "test": [(tmp_path / "t.sbs", None)]}
    seen = []

    def record(path, **kw):
        seen.append((path.name, kw.get("probe", "probability")))
        return [], [], {"reports": 0}

    monkeypatch.setattr(operating, "record", record)
    runs, _ = pattern_study.run(sets, list(pattern_study.detectors(("kf",), radius=True)), tmp_path, log=None)
    assert ("v.sbs", "radius") not in seen and ("t.sbs", "radius") in seen and ("v.sbs", "probability") in seen
    assert set(runs) == {("validation", "kf"), ("test", "kf"), ("test", "kf bare minima"), ("test", "kf radius 0.9")}


def test_a_detectors_recordings_come_back_as_they_were_saved_and_missing_ones_say_what_to_run(tmp_path):
    events = [("observe", 10.0, [{"a": "AAAAAA", "b": "BBBBBB", "t": 9.5, "probability": 0.03}]),
              ("observe", 11.0, []), ("drop", 12.0, ["AAAAAA"]), ("close_all", 13.0, [])]
    sets, runs = {}, {}
    for name in ("validation", "test"):
        for k, seed in enumerate(em.SEEDS[name]):
            path = tmp_path / f"{name}_{seed}.sbs"
            path.write_text("")
            truth = pd.DataFrame({"a_hex": ["AAAAAA"], "b_hex": ["BBBBBB"], "los": [bool(k)]})
            sets.setdefault(name, []).append((path, truth))
            runs.setdefault((name, "kf"), []).append((events[k:], truth))
    pattern_study.save_recordings(runs, sets, "kf", tmp_path)
    back_sets, back_runs = pattern_study.recordings(tmp_path, "kf")
    assert [p for p, _ in back_sets["test"]] == [p for p, _ in sets["test"]]
    for key, feeds in runs.items():
        for (ev, truth), (ev2, truth2) in zip(feeds, back_runs[key]):
            assert ev2 == ev
            pd.testing.assert_frame_equal(truth2, truth)
    with pytest.raises(FileNotFoundError, match="run chapter 8"):
        pattern_study.recordings(tmp_path, "imm")
