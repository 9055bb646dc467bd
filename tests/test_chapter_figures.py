"""Every figure of a chapter is numbered and captioned: the cell that draws it is followed by a one-sentence
caption, ``**Figure N.M.** ...`` (N the chapter, M counting its figures in order; a cell that draws two figures:
``**Figures N.M and N.M+1.**``)."""
import json
import re

import pytest

from rlstm_utils.core import paths

CHAPTERS = sorted((paths.PROJECT_ROOT / "notebooks").glob("0*.ipynb"))
DRAWS = re.compile(r"plots\.save\(|explore\.show\(")
CAPTION = re.compile(r"\*\*Figures? (\d+)\.(\d+)(?: and (\d+)\.(\d+))?\.\*\* \S")


@pytest.mark.parametrize("path", CHAPTERS, ids=lambda p: p.stem)
def test_every_figure_is_numbered_and_captioned_in_order(path):
    chapter = int(path.name[:2])
    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    expected = 1
    for i, cell in enumerate(cells):
        src = "".join(cell["source"])
        if cell["cell_type"] != "code" or not DRAWS.search(src):
            continue
        caption = "".join(cells[i + 1]["source"]) if i + 1 < len(cells) else ""
        m = CAPTION.match(caption)
        assert cells[i + 1]["cell_type"] == "markdown" and m, f"{path.name} cell {i}: no caption after the figure"
        assert (int(m[1]), int(m[2])) == (chapter, expected), f"{path.name} cell {i}: {caption[:40]!r}"
        expected += 2 if m[3] else 1
        assert len(caption.splitlines()) == 1, f"{path.name} cell {i}: a caption is one line"
    assert expected > 1, f"{path.name} draws no figure"
