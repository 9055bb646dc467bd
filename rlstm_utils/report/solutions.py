"""The worked solutions (``notebooks/solutions/``) executed in the report, each after its chapter.

A paper-profile report runs each chapter's solutions once, on the dataset its exercises are about (chapter 1's on
``adsb-real``, the others on ``uav-sim``), against the report's own data and results folders, which they read and
never write, at the report's profile: an answer that compares with its chapter's run then names that run's settings
(at another profile it would not), and an answer that reruns part of its chapter's study (chapter 6, chapter 8's
exercise 4) has enough data to show what its exercise asks (at the quick profile a few encounters show nothing):
2 to 70 s each at the paper profile. Chapter 8's answers replay the chapter's own recordings. The executed copies go
to ``<out>/solutions/`` with their HTML, and each chapter's exercises link there.
"""
from __future__ import annotations

import re
from pathlib import Path

from ..core import paths
from .chapters import NOTEBOOKS

FOLDER = "solutions"
DATASET = {name: "adsb-real" if name == "01_data_cleaning" else "uav-sim" for name in NOTEBOOKS}
LINK = re.compile(r'href="solutions/([\w-]+)\.ipynb"')


def source(chapter: str) -> Path:
    return paths.NOTEBOOKS / FOLDER / f"{chapter}_solutions.ipynb"


def wanted(chapters, datasets) -> dict:
    """{chapter: dataset} of the solutions a report of ``chapters`` on ``datasets`` runs."""
    return {c: DATASET[c] for c in chapters if DATASET[c] in datasets}


def link(html: str) -> str:
    """A chapter's links to its worked solutions (``solutions/NN_name_solutions.ipynb``, right from the notebooks'
    folder) pointed at their executed HTML in the report."""
    return LINK.sub(rf'href="../{FOLDER}/\1.html"', html)


def job(chapter: str, parameters: dict, out: Path) -> tuple[Path, Path, dict, str]:
    """What running ``chapter``'s solutions with the dataset's ``parameters`` (its folders and profile) is: the
    notebook, its executed copy in ``out/solutions/``, the parameters and the label an error names
    (:func:`rlstm_utils.report.build.run_solutions` runs it)."""
    return source(chapter), Path(out) / FOLDER / source(chapter).name, dict(parameters), f"[solutions] {chapter}"


__all__ = ["DATASET", "FOLDER", "job", "link", "source", "wanted"]
