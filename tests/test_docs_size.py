"""The docs stay easy to read: the README at most 200 lines, every page of docs/ at most 350, and docs/ at
most 2,200 lines in all."""
from rlstm_utils.core import paths

ROOT = paths.PROJECT_ROOT
README_MAX, PAGE_MAX, DOCS_MAX = 200, 350, 2200


def _lines(path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def _pages():
    return sorted((ROOT / "docs").glob("*.md"))


def test_the_readme_fits_200_lines():
    assert _lines(ROOT / "README.md") <= README_MAX


def test_no_page_is_longer_than_350_lines():
    over = {p.name: _lines(p) for p in _pages() if _lines(p) > PAGE_MAX}
    assert not over, f"docs pages over {PAGE_MAX} lines: {over}; cut or split them"


def test_the_docs_fit_2200_lines_in_all():
    total = sum(_lines(p) for p in _pages())
    assert total <= DOCS_MAX, f"docs/ is {total} lines, over {DOCS_MAX}: cut before adding"
