"""The worked solutions (notebooks/solutions/): one per chapter, every exercise answered, and each runs
headless against the quick report's folders."""
import math
import re

import nbformat
import pytest

from rlstm_utils.core import paths
from rlstm_utils.report import chapters

SOLUTIONS = paths.NOTEBOOKS / "solutions"

# one computed value per notebook, read from its printed output: (pattern, check of the captured group)
SANITY = {
    "01_data_cleaning": (r"median interval 2\.00 s -> ([\d.]+) s", lambda v: float(v) == 1.0),
    "02_normalisation": (r"identical predictions under both frames: (\w+)", lambda v: v == "True"),
    "03_baselines": (r"relative difference to geodesic median ([\d.e+-]+)", lambda v: 0 <= float(v) < 0.01),
    "04_rlstm": (r"error x([\d.]+), capacity x([\d.]+)", lambda v: math.isfinite(float(v)) and float(v) > 0),
    "05_error_analysis": (r"best network / best motion model: ([\d.]+)x by mean", lambda v: float(v) > 0),
    "06_beyond": (r"without the report times x([\d.]+)", lambda v: math.isfinite(float(v)) and float(v) > 0),
    "07_surveillance": (r"same alerts \(time, pair, state\): (\w+)", lambda v: v == "True"),
    "08_alerts": (r"replayed equals run: (\w+)", lambda v: v == "True"),
}
DATASET = {"01_data_cleaning": "adsb-real"}      # chapter 1's exercises are about recorded ADS-B


def exercises(nb) -> int:
    """The number of exercises in a chapter's last "Exercises" cell."""
    cell = [c for c in nb.cells if c.cell_type == "markdown" and "Exercises" in c.source][-1]
    return len(re.findall(r"^\d+\. ", cell.source.split("Exercises", 1)[1], flags=re.M))


@pytest.mark.parametrize("chapter", chapters.NOTEBOOKS)
def test_every_exercise_has_a_worked_solution_and_the_source_has_no_outputs(chapter):
    chap = nbformat.read(paths.NOTEBOOKS / f"{chapter}.ipynb", as_version=4)
    sol = nbformat.read(SOLUTIONS / f"{chapter}_solutions.ipynb", as_version=4)
    headers = [c for c in sol.cells if c.cell_type == "markdown" and c.source.startswith("## Exercise")]
    assert len(headers) == exercises(chap), chapter
    assert all(not c.get("outputs") and c.get("execution_count") is None for c in sol.cells if c.cell_type == "code")
    tagged = [c for c in sol.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1 and "profile: str" in tagged[0].source and "data_root: str" in tagged[0].source


ALONE = ("07_surveillance",)   # its answers read neither the data nor the report folders


@pytest.fixture(scope="session")
def zygote():
    """The warm process the solutions' kernels are forked from, as the report's chapters are
    (:mod:`rlstm_utils.report.warmkernels`): torch, pandas and the package imported once per worker, not in
    every kernel (~5 s each); None, and kernels started as usual, where the report would do the same."""
    from rlstm_utils.report import warmkernels

    if not warmkernels.enabled():
        yield None
        return
    z = warmkernels.Zygote()
    yield z
    z.close()


@pytest.mark.heavy
@pytest.mark.slow      # runs the solutions notebooks that read the quick report after it (most of it the fixture)
@pytest.mark.parametrize("chapter", [c for c in chapters.NOTEBOOKS if c not in ALONE])
def test_solutions_run_on_the_quick_report(quick_report, chapter, tmp_path, zygote):
    run_solutions(chapter, tmp_path, quick_report["data"], quick_report["out"], zygote)


@pytest.mark.heavy
@pytest.mark.slow      # without the quick report: on the other worker, beside it
@pytest.mark.parametrize("chapter", ALONE)
def test_solutions_that_read_no_report_run_alone(chapter, tmp_path, zygote):
    run_solutions(chapter, tmp_path, tmp_path / "data", tmp_path / "reports", zygote)


def run_solutions(chapter, tmp_path, data_root, reports_root, zygote=None):
    """Execute ``chapter``'s worked solutions headless (quick profile) in a fresh kernel (forked from
    ``zygote`` when given): no cell fails and its sanity value holds."""
    import papermill as pm

    from rlstm_utils.report.warmkernels import WarmKernelManager

    src = SOLUTIONS / f"{chapter}_solutions.ipynb"
    given = dict(profile="quick", dataset=DATASET.get(chapter, "uav-sim"), data_root=str(data_root),
                 reports_root=str(reports_root))
    declared = pm.inspect_notebook(str(src))
    target = tmp_path / src.name
    WarmKernelManager.zygote = zygote      # set here: a report built in this process in between unsets it
    try:
        pm.execute_notebook(src, target, parameters={k: v for k, v in given.items() if k in declared},
                            cwd=str(SOLUTIONS), progress_bar=False, kernel_name="python3",
                            extra_arguments=["--IPKernelApp.log_level=ERROR"],
                            kernel_manager_class=WarmKernelManager)
    finally:
        WarmKernelManager.zygote = None
    nb = nbformat.read(target, as_version=4)
    text = "\n".join(o.get("text", "") + o.get("data", {}).get("text/plain", "")
                     for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert not [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    pattern, ok = SANITY[chapter]
    found = re.search(pattern, text)
    assert found and ok(found.group(1)), (chapter, pattern)
