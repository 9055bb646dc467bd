"""Where things live. Every path in the project comes from here, never from a cell."""
from __future__ import annotations

from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
DATA = PROJECT_ROOT / "data"
RAW = DATA / "raw"
PROCESSED = DATA / "processed"
NOTEBOOKS = PROJECT_ROOT / "notebooks"
REPORTS = PROJECT_ROOT / "reports"

DATASETS = ("adsb-real", "uav-sim")


def raw_dir(dataset: str, root: Path | None = None) -> Path:
    """``data/raw/<dataset>/``: written once, never modified afterwards."""
    return (root or RAW) / dataset


def processed_dir(dataset: str, root: Path | None = None) -> Path:
    """``data/processed/<dataset>/``: derived artefacts, safe to delete and regenerate."""
    return (root or PROCESSED) / dataset
