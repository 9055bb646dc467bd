"""Every work a chapter cites is in docs/references.md, and every acronym its prose uses is spelled out in
docs/glossary.md."""
import json
import re

import pytest

from rlstm_utils.core import paths

ROOT = paths.PROJECT_ROOT
CHAPTERS = sorted((ROOT / "notebooks").glob("0*.ipynb"))
CITE = re.compile(r"\[\[([A-Za-z0-9]+)\]\]")
ACRONYM = re.compile(r"(?<![\w-])[A-Z][A-Z0-9]+(?:-[A-Z0-9]+)?(?![\w-])")
NOT_ACRONYMS = re.compile(r"^(?:I{1,3}|IV|VI{0,3}|T\d|README)$")     # Sec. II, IV; T1..T7; a file name


def _markdown(path) -> str:
    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    return "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")


def acronyms(text: str) -> set[str]:
    text = CITE.sub(" ", text)
    text = re.sub(r"```.*?```|\$\$.*?\$\$", " ", text, flags=re.S)
    text = re.sub(r"\$[^$]*\$|`[^`]*`|\]\([^)]*\)", " ", text)
    return {a for a in ACRONYM.findall(text) if not NOT_ACRONYMS.match(a)}


@pytest.mark.parametrize("path", CHAPTERS, ids=lambda p: p.stem)
def test_every_citation_is_in_the_references_and_every_acronym_in_the_glossary(path):
    text = _markdown(path)
    references = (ROOT / "docs" / "references.md").read_text(encoding="utf-8")
    glossary = (ROOT / "docs" / "glossary.md").read_text(encoding="utf-8")
    missing = [k for k in CITE.findall(text) if f"[{k}]" not in references]
    assert not missing, f"{path.name} cites works docs/references.md does not list: {missing}"
    unknown = sorted(a for a in acronyms(text) if not re.search(rf"(?<![\w-]){re.escape(a)}(?![\w])", glossary))
    assert not unknown, f"{path.name} uses acronyms docs/glossary.md does not spell out: {unknown}"


def test_the_check_sees_an_acronym_and_skips_code_math_and_citations():
    assert acronyms("The ATC (`FOO`) and $ABC$ with [[DO365]], Sec. IV, T3") == {"ATC"}
