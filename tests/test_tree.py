"""The repository speaks of itself in its own terms: no tracked text names the project's internal work log
(numbered work periods, ticket numbers). A reader has commits, dates and machines, not those."""
import re
import subprocess

import pytest

from rlstm_utils.core import paths

# a numbered work period or ticket, or a reference to the ticket or the work period at hand
WORK_LOG = re.compile(
    r"\b(?:session|round|issue|ticket|sprint)[- ]?#?\d+\b"
    r"|\bissue #?\d+|#\d{1,4}\b(?=[^\w]*(?:item|issue))"
    r"|\b(?:this|that|previous|earlier|last|next|a later|the same) session\b"
    r"|\bthe issue'?s?\b(?! tracker)"
    r"|\bin (?:round|session) \d",
    re.IGNORECASE)
# text formats only; the executed report and third-party files are not the project's prose
SKIP = ("reports/", "rlstm_utils/report/static/", "tests/data/")
TEXT = (".py", ".md", ".ipynb", ".toml", ".txt", ".c", ".cfg", ".yml", ".yaml", ".json", ".csv", "")


def _tracked():
    try:
        out = subprocess.run(["git", "ls-files"], cwd=paths.PROJECT_ROOT, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    for name in out.stdout.splitlines():
        path = paths.PROJECT_ROOT / name
        if name.startswith(SKIP) or not path.is_file() or not name.endswith(TEXT) and "." in path.name:
            continue
        yield name, path


def hits(text: str) -> list[str]:
    return [m.group(0) for m in WORK_LOG.finditer(text)]


def test_no_tracked_file_names_the_work_log():
    found = []
    for name, path in _tracked():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if hits(line):
                found.append(f"{name}:{n}: {line.strip()[:100]}")
    assert not found, "work-log references (name a commit, date and machine instead):\n" + "\n".join(found)


# the examples are put together here, so that this file itself holds none of the wording
S, R, I = "sess" + "ion", "rou" + "nd", "iss" + "ue"
@pytest.mark.parametrize("text", [f"measured in {S} 5", f"{R.title()} 2 adds", f"{I} 14's target", f"{I} #12",
                                  f"the target of the {I}", f"this {S}'s kernel", f"the {S}-7 kernel"])
def test_the_pattern_catches_work_log_wording(text):
    assert hits(text)


@pytest.mark.parametrize("text", ["start_new_session=True", "a pytest session fixture", "scope='session'",
                                  "measured at 22f780f (2026-12-17, 2-core AMD EPYC)", "rounds of three calls",
                                  "round-robin from held-out flights", "the issue tracker"])
def test_the_pattern_leaves_ordinary_words(text):
    assert not hits(text)
