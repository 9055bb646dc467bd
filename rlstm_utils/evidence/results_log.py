"""The results log of the frozen test sets: one JSON line per scoring, appended, never rewritten.

A test set is scored once per detector change. Each line names the set (``bluesky-4001``), the
detector and what fixes it (``detector_key``: its weights' digest for a learned one, the commit for a
motion model), the commit, date and machine of the run, the threshold chosen on validation and the
counts with their intervals. :func:`check_unscored` refuses to score a (set, detector key) pair that the
log already holds, unless the caller says so -- and then the line says ``"again": true``, so a reader
sees how often a test set was looked at. A detector added later is scored with the Kalman filter run again
beside it (the reference of its ratio and paired test): :func:`scored` tells which lines a run adds.
"""
from __future__ import annotations

import json
from pathlib import Path


class AlreadyScored(RuntimeError):
    pass


def lines(path) -> list[dict]:
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for k, raw in enumerate(path.read_text().splitlines(), 1):
        if raw.strip():
            try:
                out.append(json.loads(raw))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}, line {k}, column {exc.colno}: not a JSON line ({exc.msg})") from None
    return out


def scored(path, test_set: str, keys: dict) -> list[str]:
    """The detectors of ``keys`` (detector -> key) that the log holds as scored on ``test_set`` with that key."""
    seen = {(r.get("set"), r.get("detector"), r.get("detector_key")) for r in lines(path)}
    return sorted(d for d, k in keys.items() if (test_set, d, k) in seen)


def check_unscored(path, test_set: str, keys: dict, again: bool = False) -> bool:
    """Raise :class:`AlreadyScored` if any detector's ``keys[detector]`` was already scored on ``test_set``
    (``again``: allow it, and return True so the new lines say so)."""
    repeated = scored(path, test_set, keys)
    if repeated and not again:
        raise AlreadyScored(f"{path}: {test_set} was already scored with {', '.join(repeated)} as they are now; "
                            "a test set is scored once per detector change (pass --again to score it anyway, "
                            "and the log will say so)")
    return bool(repeated)


def append(path, rows: list[dict]) -> None:
    """Append one JSON line per row (the folder made first)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        for row in rows:
            f.write(json.dumps(row, sort_keys=False, default=float) + "\n")


__all__ = ["AlreadyScored", "append", "check_unscored", "lines", "scored"]
