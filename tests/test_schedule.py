"""The report's task scheduler: dependencies, the order it picks, and its workers' line protocol."""
import sys

import pytest

from rlstm_utils.core.errors import ReportError
from rlstm_utils.report import schedule

CHAPTERS = ["01_data_cleaning", "02_normalisation", "03_baselines", "04_rlstm", "05_error_analysis", "06_beyond"]
COSTS = {("adsb-real", "01_data_cleaning"): 23, ("adsb-real", "02_normalisation"): 9, ("adsb-real", "03_baselines"): 49,
         ("adsb-real", "04_rlstm"): 75, ("adsb-real", "05_error_analysis"): 61, ("adsb-real", "06_beyond"): 87,
         ("uav-sim", "01_data_cleaning"): 17, ("uav-sim", "02_normalisation"): 11, ("uav-sim", "03_baselines"): 49,
         ("uav-sim", "04_rlstm"): 46, ("uav-sim", "05_error_analysis"): 37, ("uav-sim", "06_beyond"): 91,
         ("uav-sim", "07_surveillance"): 114, schedule.WARM: 60}     # a paper-profile report, seconds


def _tasks(costs=COSTS):
    return schedule.plan({"adsb-real": CHAPTERS, "uav-sim": CHAPTERS + ["07_surveillance"]},
                         warm_for="07_surveillance", costs=costs)


def test_chapters_wait_for_the_one_before_and_chapter_7_only_for_the_model():
    tasks = _tasks()
    assert tasks["adsb-real", "01_data_cleaning"].after == []
    assert tasks["adsb-real", "04_rlstm"].after == [("adsb-real", "03_baselines")]
    assert tasks["uav-sim", "07_surveillance"].after == [schedule.WARM]
    assert tasks[schedule.WARM].after == [] and tasks[schedule.WARM].cost == 60
    both = schedule.plan({"uav-sim": CHAPTERS + ["07_surveillance", "08_alerts"]},
                         warm_for=("07_surveillance", "08_alerts"))     # as the report plans them
    assert both["uav-sim", "08_alerts"].after == both["uav-sim", "07_surveillance"].after == [schedule.WARM]
    no_seven = schedule.plan({"adsb-real": CHAPTERS}, warm_for="07_surveillance")
    assert schedule.WARM not in no_seven                       # no chapter 7: no default model to train
    assert no_seven["adsb-real", "06_beyond"].cost == schedule.COST["06_beyond"]


def test_each_chapters_worked_solutions_run_after_that_chapter_and_its_page_links_to_them():
    from rlstm_utils.report import solutions

    wanted = solutions.wanted(CHAPTERS + ["07_surveillance"], ["adsb-real", "uav-sim"])
    assert wanted["01_data_cleaning"] == "adsb-real" and wanted["03_baselines"] == "uav-sim" and len(wanted) == 7
    tasks = schedule.plan({"adsb-real": CHAPTERS, "uav-sim": ["03_baselines"]}, solutions=wanted,
                          costs={(schedule.SOLUTIONS, "03_baselines"): 9.0})
    assert tasks[schedule.SOLUTIONS, "01_data_cleaning"].after == [("adsb-real", "01_data_cleaning")]
    assert tasks[schedule.SOLUTIONS, "03_baselines"].after == [("uav-sim", "03_baselines")]
    assert tasks[schedule.SOLUTIONS, "03_baselines"].cost == 9.0
    assert tasks[schedule.SOLUTIONS, "04_rlstm"].after == []            # its chapter is not in this run
    assert tasks[schedule.SOLUTIONS, "04_rlstm"].cost == schedule.COST["solutions"]
    assert solutions.wanted(CHAPTERS, ["uav-sim"]).get("01_data_cleaning") is None    # its dataset is not run
    page = '<a href="solutions/04_rlstm_solutions.ipynb">x</a> <a href="../docs/a.md">'
    assert solutions.link(page) == '<a href="../solutions/04_rlstm_solutions.html">x</a> <a href="../docs/a.md">'
    assert all(solutions.source(c).exists() for c in wanted)


def test_the_chosen_order_is_near_the_bound():
    tasks = _tasks()
    priority, seconds = schedule.order(tasks, 2)
    assert seconds == schedule.simulate(tasks, priority, 2)
    total = sum(t.cost for t in tasks.values())
    assert seconds >= total / 2 and seconds < 1.05 * total / 2     # two workers, nearly never idle
    assert schedule.order(tasks, 2) == (priority, seconds)        # seeded: the same order every time
    assert schedule.simulate(tasks, priority, 1) == pytest.approx(total)


# a fresh clone's paper report (2-core AMD EPYC, 2026-12-24): the seconds its committed manifest held (partial
# reruns with warm caches; no default model to train), and the seconds each task then took
LAST = {"adsb-real": (14, 10, 43, 79, 34, 61), "uav-sim": (10, 9, 43, 60, 28, 62, 98, 425),
        "solutions": (12, 2, 18, 40, 14, 71, 15, 54)}
FRESH = {"adsb-real": (39, 7, 47, 93, 32, 73), "uav-sim": (30, 7, 42, 59, 34, 75, 111, 381),
         "solutions": (18, 2, 16, 39, 15, 70, 20, 37), "warm": 0}


def _report(seconds):
    from rlstm_utils.report import chapters, solutions

    names = list(chapters.NOTEBOOKS)
    costs = {(ds if ds != "solutions" else schedule.SOLUTIONS, n): float(s)
             for ds, row in seconds.items() if ds != "warm" for n, s in zip(names, row)}
    if "warm" in seconds:
        costs[schedule.WARM] = float(seconds["warm"])
    return schedule.plan({"adsb-real": names[:6], "uav-sim": names}, warm_for=("07_surveillance", "08_alerts"),
                         costs=costs, solutions={n: solutions.DATASET[n] for n in names})


def test_an_order_chosen_on_last_runs_seconds_holds_when_they_change():
    priority, _ = schedule.order(_report(LAST), 2)
    fresh = _report(FRESH)
    ran = schedule.simulate(fresh, priority, 2)
    bound = sum(t.cost for t in fresh.values()) / 2
    assert ran < 1.03 * bound       # fitted to LAST's exact seconds: 692 s, 1.11x


def test_costs_come_from_a_previous_manifest():
    manifest = {"wall_s": {"uav-sim": {"01_data_cleaning": 17.0}}, "warm_default_model_s": {"uav-sim": 60.5}}
    assert schedule.costs_from(manifest) == {("uav-sim", "01_data_cleaning"): 17.0, schedule.WARM: 60.5}


WORKER = """
import json, sys
for line in sys.stdin:
    ds, name = json.loads(line)
    print("working on", ds, name, flush=True)
    result = {"error": f"[{ds}] {name} failed"} if name == "02_b" else {"seconds": len(name)}
    print("@result " + json.dumps(result), flush=True)
"""


def test_workers_run_every_task_and_the_first_failure_stops_the_run():
    ok = schedule.plan({"a": ["01_x", "03_zz"], "b": ["01_y"]})
    done = schedule.run(ok, [sys.executable, "-c", WORKER], jobs=2)
    assert done == {("a", "01_x"): {"seconds": 4}, ("a", "03_zz"): {"seconds": 5}, ("b", "01_y"): {"seconds": 4}}
    failing = schedule.plan({"a": ["01_x", "02_b", "03_zz"]})
    with pytest.raises(ReportError, match=r"\[a\] 02_b failed"):
        schedule.run(failing, [sys.executable, "-c", WORKER], jobs=2)
