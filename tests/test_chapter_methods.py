"""Each method a chapter introduces is built once from scratch in a visible cell and checked there against the
library call on the same input (an ``assert`` in that cell), before the library runs the full study. The cells
themselves run in every quick report (tests/test_report.py), so their asserts are tested there; this keeps them."""
import json

import pytest

from rlstm_utils.core import paths

# chapter: (what the from-scratch cell defines or computes, the library call it is checked against)
METHODS = {
    "03_baselines": [("def kalman_cv_scratch", "kinematics.kalman_cv("), ("def imm_step_scratch", "imm.imm_step(")],
    "04_rlstm": [("def rlstm_scratch", "demo.predictions")],
    "06_beyond": [("prior + turn(", "res.predict(")],
    "08_alerts": [("rng.standard_normal", "probability.loss_probability("), ("def hysteresis", "AlertBook(")],
}


def _code_cells(chapter) -> list[str]:
    cells = json.loads((paths.NOTEBOOKS / f"{chapter}.ipynb").read_text(encoding="utf-8"))["cells"]
    return ["".join(c["source"]) for c in cells if c["cell_type"] == "code"]


@pytest.mark.parametrize("chapter", sorted(METHODS))
def test_each_method_is_built_from_scratch_and_asserted_equal_to_the_library(chapter):
    cells = _code_cells(chapter)
    for scratch, library in METHODS[chapter]:
        built = [i for i, c in enumerate(cells) if scratch in c]
        assert built, f"{chapter}: no cell builds {scratch!r}"
        checked = [i for i in range(built[0], len(cells)) if library in cells[i] and "assert" in cells[i]]
        assert checked, f"{chapter}: {scratch!r} is never asserted equal to {library!r}"
