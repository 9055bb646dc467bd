"""A results folder (``evaluate --out``, ``sweep --out``): what may be written there and how.

A folder holding earlier results is refused unless ``overwrite``; a run writes into a temporary folder beside
it (:func:`temporary`) and moves its files into place only once all are complete, the summaries and
``run.json`` last (:func:`move_into_place`); a run that fails or is interrupted leaves no result that looks
current, only its ``run.json`` with the outcome and, when cleaning ran, its cleaning log
(:func:`record_failure`).
"""
from __future__ import annotations

import datetime
import errno
import json
import logging
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from ..core import paths
from ..core.errors import ConfigError, OutputError, RLSTMError
from .horizons import FILE as HORIZONS

# every result evaluate, its partitioned path or a sweep writes (predictions/: one parquet file a partition)
RESULTS = ("predictions.csv", "predictions", HORIZONS, "summary.csv", "sweep_summary.csv", "cleaning_log.csv",
           "run.json")
WRITE_ERRNOS = {errno.ENOSPC, errno.EIO, errno.EDQUOT, errno.EROFS, errno.EFBIG}   # an output that fails
LAST = ("summary.csv", "sweep_summary.csv", "run.json")      # moved last, in this order: run.json says it is done


def check(out, overwrite: bool = False) -> Path:
    """Refuse an ``--out`` that cannot hold results: a file, a folder under a file, one that cannot be
    written, or one holding earlier results (unless ``overwrite``). Makes its parent."""
    out = Path(out)
    for p in (out, *out.parents):
        if p.exists() and not p.is_dir():
            where = "is a file" if p == out else f"is under {p}, which is a file"
            raise ConfigError(f"--out {out} {where}; give a folder")
    if out.is_dir():
        earlier = [f + ("/" if f == "predictions" else "") for f in RESULTS if (out / f).exists()]
        if earlier and not overwrite:
            raise ConfigError(f"--out {out} holds earlier results ({', '.join(earlier)}); "
                              f"pass --overwrite to replace them, or choose another folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create its folder ({exc.strerror or exc})") from None
    for p in (out, out.parent):
        if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
            raise ConfigError(f"--out {out}: {p} is not writable")
    return out


def temporary(out: Path) -> Path:
    """A new temporary folder beside ``out`` (``.<name>.tmp-*``) that the results are written into and
    then moved into place; its mode is what a folder made by ``mkdir`` would get (the umask's), not
    ``mkdtemp``'s private 0700."""
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write beside it in {out.parent} ({exc.strerror or exc})") from None
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)
    return tmp


def remove_results(out: Path) -> None:
    """Every earlier result in ``out``, run.json first (a folder without it was never finished)."""
    for name in reversed(RESULTS):
        target = out / name
        if target.is_dir():
            shutil.rmtree(target, ignore_errors=True)
        else:
            target.unlink(missing_ok=True)


def move_into_place(tmp: Path, out: Path) -> None:
    """The finished run's results from ``tmp`` into ``out``: the whole folder at once when ``out`` is new or
    empty, else the earlier results removed first (one this run does not write, such as ``horizons.csv``,
    too) and the new ones moved file by file, :data:`LAST` last."""
    if out.is_dir() and not any(out.iterdir()):
        out.rmdir()
    if not out.exists():
        os.replace(tmp, out)
        return
    remove_results(out)
    names = [n for n in RESULTS if (tmp / n).exists()]
    for name in sorted(names, key=lambda n: LAST.index(n) + 1 if n in LAST else 0):
        os.replace(tmp / name, out / name)
    shutil.rmtree(tmp, ignore_errors=True)


def record_failure(tmp: Path, out: Path, record: dict) -> None:
    """A failed run: no results that look current in ``out``; its cleaning log and ``run.json``."""
    out.mkdir(exist_ok=True)
    remove_results(out)
    if (tmp / "cleaning_log.csv").exists():
        os.replace(tmp / "cleaning_log.csv", out / "cleaning_log.csv")
    write_json(out / "run.json", record)


def now() -> str:
    """The time now, UTC, to the second (``run.json``'s ``started`` and ``ended``)."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def write_json(path: Path, record: dict) -> None:
    paths.write_atomic(path, lambda tmp: tmp.write_text(json.dumps(record, indent=1, default=str) + "\n"))


@contextmanager
def writing(out: Path, record: dict):
    """``with writing(out, record) as tmp:`` the run writes its results into ``tmp`` and sets ``record``'s
    outcome (``"ok"``) and counts; at the end of the block ``record`` is stamped ``ended``, written as ``run.json``
    and everything moved into ``out``. A block that raises (or is interrupted) leaves :func:`record_failure`'s
    folder, its outcome in ``run.json``; a disk that is full or read-only is one OutputError line."""
    log = logging.getLogger(__name__)
    tmp = temporary(out)
    try:
        yield tmp
        record.update(ended=now())
        write_json(tmp / "run.json", record)
        move_into_place(tmp, out)
    except BaseException as exc:
        record.update(ended=now(), outcome="interrupted" if isinstance(exc, KeyboardInterrupt) else f"error: {exc}")
        try:
            record_failure(tmp, out, record)
        except OSError as write_error:
            log.debug("could not record the failure in %s: %s", out, write_error)
        if isinstance(exc, OSError) and not isinstance(exc, RLSTMError) and exc.errno in WRITE_ERRNOS:
            raise OutputError(f"--out {out}: cannot write the results ({exc.strerror}); nothing in it looks "
                              f"complete") from None
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


__all__ = ["LAST", "RESULTS", "WRITE_ERRNOS", "check", "move_into_place", "now", "record_failure", "remove_results",
           "temporary", "write_json", "writing"]
