"""Where a measurement comes from: the commit, whether the tree had uncommitted changes, the date, the machine.

Benchmarks and the shipped weights record these beside their numbers, so that a reader can name a result by
its commit, date and machine.
"""
from __future__ import annotations

import os
import platform
import subprocess
from datetime import date

from . import paths


def machine() -> str:
    """``"<cores>-core <CPU model>"`` as ``/proc/cpuinfo`` names it (the architecture where it cannot be read)."""
    try:
        with open("/proc/cpuinfo") as f:
            name = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        name = platform.machine()
    return f"{os.cpu_count()}-core {name}"


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=paths.PROJECT_ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def code_version(folders=("rlstm_utils", "benchmarks")) -> dict:
    """The commit (7 hex digits, ``unknown`` outside a git checkout), whether ``folders`` had uncommitted
    changes, today's date and :func:`machine`: read once, when a run starts."""
    return {"commit": _git("rev-parse", "HEAD")[:7] or "unknown",
            "dirty": bool(_git("status", "--porcelain", *folders)), "date": date.today().isoformat(),
            "machine": machine()}


__all__ = ["code_version", "machine"]
