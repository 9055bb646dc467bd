"""A number in a chapter's prose never claims to come from the run: what the run computes is printed by a cell,
formatted from its variables (``print(f"...")``, ``Markdown(f"...")``), so it agrees with the output beside it on
either dataset and any profile. The markdown may hold section numbers, the settings its own code sets, the paper's
numbers, and the facts listed below with why each is not a result of the run."""
import json
import re

import pytest

from rlstm_utils.core import paths

ROOT = paths.PROJECT_ROOT
CHAPTERS = sorted((ROOT / "notebooks").glob("0*.ipynb"))
PAPER = (ROOT / "rlstm_utils" / "studies" / "paper.py").read_text(encoding="utf-8")   # the paper's numbers
REFS = re.compile(r"(?:§|[Ss]ections?|[Cc]hapters?|Figures?|Figs?\.|Tables?|[Ee]qs?\.|[Ss]ec\.|Alg\.|lines?|item)"
                  r"\s*\d+(?:\.\d+)?(?:\s*(?:–|-|,|and)\s*\d+(?:\.\d+)?)*")
# what reads like a measurement: a decimal, a percentage, "N of M", a range with a unit
TOKENS = re.compile(r"\d[\d,]*(?:\.\d+)?\s?%|\d+ (?:of|out of) \d+|"
                    r"\d[\d,]*(?:\.\d+)?\s?(?:–|-)\s?\d[\d,]*(?:\.\d+)?\s?(?:s|m|km|%|x)\b|\d*\.\d+")
DESIGN = "the encounter generator's or scenario's design (rlstm_utils.data.patterns, encounters), not results"
LEVELS = "a level or band the protocol fixes"
EVERYWHERE = {"2–3 s": "the paper's broadcast interval (Sec. IV)"}
ALLOWED = {
    "02": {"0.1 %": "an exercise's hypothetical precision"},
    "03": {t: "eq. 4's constants and the metres per degree the paper's text names" for t in
           ("114.1", "89.9", "111.1", "111.7", "111.3")} | {"95 %": LEVELS},
    "05": {"0.01": "the paper's learning rate"},
    "06": {"2–30 s": "the look-aheads section 6.7 studies"},
    "07": {**{t: DESIGN for t in ("90–160 m", "35–55 m", "350–500 m", "80–100 m", "0.2", "0–20 m", "0–6 m")},
           "95 %": LEVELS},
    "08": {**{t: DESIGN for t in ("40–120 m", "15–45 s", "80–300 m", "120–200 s", "0–45 m", "55–150 m", "18–45 m",
                                  "150–400 m", "300–1000 m", "80–150 m", "1.5–4 m", "0.2", "55–300 m", "200–600 m",
                                  "60–300 m", "100–300 m", "3–10 m", "0–12 m", "1–5 s")},
           **{t: LEVELS for t in ("95 %", "90 %", "92 %", "0.9", "0.1", "10–120 s")},
           **{t: "the 90 % points of a 2D and of a 1D Gaussian, constants" for t in ("2.15", "1.64")}},
}


def _prose(text: str, chapter: str) -> str:
    text = re.sub(r"\$\$.*?\$\$", " ", text, flags=re.S)
    text = re.sub(r"\$[^$]*\$|`[^`]*`|https?://\S+", " ", text)
    text = re.sub(r"\]\([^)]*\)", "]", text)
    text = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))     # headings
    text = REFS.sub(" ", text)
    return re.sub(rf"(?<![\d.]){int(chapter)}\.\d(?![\d.])", " ", text)         # this chapter's sections


NUMBER = re.compile(r"\d[\d,]*(?:\.\d+)?|\.\d+")


def _numbers(text: str) -> set[str]:
    return {n.replace(",", "") for n in NUMBER.findall(text)}


def typed_in(path) -> list[tuple[int, str]]:
    """(cell, number) of every measurement-like number in ``path``'s markdown that the allowed facts do not
    account for: a range or an "N of M" always needs one; a decimal or a percentage may also be a number its code
    or the paper states."""
    chapter = path.name[:2]
    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    known = _numbers("\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")) | _numbers(PAPER)
    allowed = {**EVERYWHERE, **ALLOWED.get(chapter, {})}
    found = []
    for i, cell in enumerate(cells):
        if cell["cell_type"] != "markdown":
            continue
        for token in (t.strip() for t in TOKENS.findall(_prose("".join(cell["source"]), chapter))):
            single = not re.search(r"–|-| of ", token)
            if token in allowed or (single and _numbers(token) <= known):
                continue
            found.append((i, token))
    return found


@pytest.mark.parametrize("path", CHAPTERS, ids=lambda p: p.stem)
def test_no_number_from_the_run_is_typed_into_the_prose(path):
    found = typed_in(path)
    assert not found, (f"{path.name}: numbers in markdown that read like results {found}: print them from the "
                       f"run's variables, or, if they are not results, list them in ALLOWED with why")


def test_the_check_sees_a_reading_typed_in(tmp_path):
    """The reading chapter 7 once had: a warning time typed into the prose."""
    nb = {"cells": [{"cell_type": "code", "source": ["level = 0.9\n"]},
                    {"cell_type": "markdown", "source": ["the motion models announce a loss a median 25–30 s before"]},
                    {"cell_type": "markdown", "source": ["an operating point at 0.0015, 10 of 25 false alerts"]}]}
    path = tmp_path / "07_example.ipynb"
    path.write_text(json.dumps(nb))
    assert typed_in(path) == [(1, "25–30 s"), (2, "0.0015"), (2, "10 of 25")]
