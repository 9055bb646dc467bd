"""Where things live. Every path in the project comes from here, never from a cell."""
from __future__ import annotations

import os
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[2]
DATA = PROJECT_ROOT / "data"
RAW = DATA / "raw"
PROCESSED = DATA / "processed"
NOTEBOOKS = PROJECT_ROOT / "notebooks"
REPORTS = PROJECT_ROOT / "reports"

DATASETS = ("adsb-real", "uav-sim")


def shown(path) -> str:
    """``path`` as a reader of this project sees it: relative to the project root when inside it (so an
    executed chapter names no folder of the machine that ran it), else as given."""
    p = Path(path)
    for q in (p.absolute(), p.resolve()):      # a folder linked into the project (data/ in a worktree) stays inside
        try:
            return str(q.relative_to(PROJECT_ROOT))
        except ValueError:
            pass
    return str(path)


def raw_dir(dataset: str, root: Path | None = None) -> Path:
    """``data/raw/<dataset>/``: written once, never modified afterwards."""
    return (root or RAW) / dataset


def processed_dir(dataset: str, root: Path | None = None) -> Path:
    """``data/processed/<dataset>/``: derived artefacts, safe to delete and regenerate."""
    return (root or PROCESSED) / dataset


def cache_dir() -> Path:
    """``~/.cache/rlstm_utils`` (``RLSTM_CACHE`` or ``XDG_CACHE_HOME`` move it): built kernels, the
    default learned model, converted ``traffic`` samples. Everything there is keyed by what made it
    and safe to delete."""
    base = os.environ.get("RLSTM_CACHE") or os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "rlstm_utils"


def write_atomic(path: Path, write) -> None:
    """``write(tmp)``, then rename ``tmp`` to ``path``: a killed write never leaves half a file, and a
    parallel reader sees all of it or nothing. The temporary name is this process's own, so two processes
    writing the same file do not write into each other's; it is removed if ``write`` fails. The folder is
    made first if it does not exist yet."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
