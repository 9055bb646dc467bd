"""Each alert class of the open-loop evaluation, on hand-made alert histories."""
import pandas as pd
import pytest

from rlstm_utils.encounters import alert_classes as ac
from rlstm_utils.feeds.sbs import DEFAULT_BASE
from rlstm_utils.surveillance.conflicts import iso

T0 = DEFAULT_BASE.timestamp()


def _records(pair, *spans):
    """Alert records of ``pair`` up over each (on, off) span (off None: never closed)."""
    out = []
    for on, off in spans:
        out.append({"t": iso(T0 + on), "a": pair[0], "b": pair[1], "state": "new"})
        if off is not None:
            out.append({"t": iso(T0 + off), "a": pair[0], "b": pair[1], "state": "closed"})
    return out


def _truth(rows):
    return pd.DataFrame(rows, columns=["a", "b", "a_hex", "b_hex", "planned", "los", "los_start", "los_end", "t_cpa",
                                       "h_cpa_m", "v_cpa_m"])


LOSS = dict(a="x", b="y", a_hex="AAAAAA", b_hex="BBBBBB", planned="conflict", los=True, los_start=100.0,
            los_end=110.0, t_cpa=105.0, h_cpa_m=10.0, v_cpa_m=2.0)


@pytest.mark.parametrize("spans, cls", [
    ([(80.0, 120.0)], "correct"),                   # up 20 s before the loss, through it
    ([(85.0, None)], "correct"),                    # exactly 15 s before, never closed
    ([(80.0, 95.0)], "short"),                      # early enough, but dropped before the loss
    ([(80.0, 90.0), (92.0, 130.0)], "short"),       # dropped and restored too late to count as warned
    ([(90.0, 130.0)], "late"),                      # first alert 10 s before the loss
    ([(105.0, 130.0)], "late"),                     # during the loss
    ([(111.0, 130.0)], "missed"),                   # after the loss ended
    ([], "missed"),
])
def test_a_loss_of_separation_gets_exactly_one_class(spans, cls):
    table = ac.classify(_records(("AAAAAA", "BBBBBB"), *spans), _truth([LOSS]))
    assert list(table.cls) == [cls]
    assert table.jitter.iloc[0] == len(spans)


def test_the_stricter_warning_requirement_turns_a_correct_alert_late():
    recs = _records(("AAAAAA", "BBBBBB"), (80.0, 120.0))
    assert ac.classify(recs, _truth([LOSS]), t_req=15.0).cls.iloc[0] == "correct"
    assert ac.classify(recs, _truth([LOSS]), t_req=25.0).cls.iloc[0] == "late"


def test_an_alert_long_before_the_loss_is_correct_and_early():
    row = ac.classify(_records(("AAAAAA", "BBBBBB"), (0.0, 120.0)), _truth([LOSS])).iloc[0]
    assert row.cls == "correct" and row.early and row.warning_s == 100.0


def test_alerts_on_pairs_that_never_lose_separation_are_incorrect_outside_the_allowed_zone_only():
    near = dict(LOSS, a_hex="CCCCCC", b_hex="DDDDDD", los=False, planned="near_miss", h_cpa_m=120.0, v_cpa_m=5.0)
    far = dict(LOSS, a_hex="EEEEEE", b_hex="FFFFFF", los=False, planned="distractor", h_cpa_m=400.0, v_cpa_m=0.0)
    recs = (_records(("CCCCCC", "DDDDDD"), (50.0, 60.0)) + _records(("EEEEEE", "FFFFFF"), (50.0, 60.0))
            + _records(("111111", "222222"), (50.0, 60.0), (70.0, 80.0)))       # a pair not in the truth at all
    table = ac.classify(recs, _truth([near, far]))
    cls = dict(zip(table.pair, table.cls))
    assert cls == {("CCCCCC", "DDDDDD"): "valid", ("EEEEEE", "FFFFFF"): "incorrect",
                   ("111111", "222222"): "incorrect"}
    r = ac.rates(table)
    assert r["incorrect"] == 2 and r["valid"] == 1 and r["losses"] == 0 and r["jitter_mean"] == pytest.approx(4 / 3)
