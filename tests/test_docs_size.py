"""The docs stay easy to read: the README at most 200 lines, every page at most 350. The pages already
longer may not grow (each is capped at its length when this rule came; the cap falls as they are split)."""
from rlstm_utils.core import paths

ROOT = paths.PROJECT_ROOT
README_MAX, PAGE_MAX = 200, 350
LONGER = {"scale.md": 688, "speed.md": 546, "alerts.md": 398, "reliability.md": 351}   # to shrink


def _lines(path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def test_the_readme_fits_200_lines():
    assert _lines(ROOT / "README.md") <= README_MAX


def test_no_page_grows_past_its_cap():
    over = {p.name: _lines(p) for p in sorted((ROOT / "docs").glob("*.md"))
            if _lines(p) > LONGER.get(p.name, PAGE_MAX)}
    assert not over, f"docs pages over {PAGE_MAX} lines (or over their cap {LONGER}): {over}; split them"
