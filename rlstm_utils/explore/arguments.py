"""The widgets' arguments, checked on entry with the command line's messages: one line naming the argument
and what it may be (a :class:`~rlstm_utils.core.errors.ConfigError`), never a KeyError, a SystemExit or a
picture that disagrees with its slider."""
from __future__ import annotations

import numbers

import numpy as np

from ..core.errors import ConfigError
from ..data.schema import REQUIRED


def integer(name: str, value, lo: int = 0, hi: int | None = None) -> int:
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= lo and (
        hi is None or value <= hi)
    if not ok:
        upto = f" and <= {hi:,}" if hi is not None else ""
        raise ConfigError(f"{name} must be an integer >= {lo}{upto}, not {value!r}")
    return int(value)


def choice(name: str, value, choices) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(sorted(choices))}, not {value!r}")
    return value


def names(name: str, value) -> list:
    """A list of predictors: one name given alone is a list of one."""
    if isinstance(value, str):
        return [value]
    try:
        out = list(value)
    except TypeError:
        raise ConfigError(f"{name} must be a list of predictor names or predictors, not {value!r}") from None
    if not out:
        raise ConfigError(f"{name} is empty: give at least one predictor")
    return out


def table(name: str, df) -> None:
    missing = [c for c in REQUIRED if c not in getattr(df, "columns", ())]
    if missing:
        raise ConfigError(f"{name} needs the columns {', '.join(REQUIRED)}; missing: {', '.join(missing)}")
    if not len(df):
        raise ConfigError(f"{name} has no rows")


def window(enu, times) -> tuple[np.ndarray, np.ndarray]:
    """``(enu, times)`` of :func:`rlstm_utils.explore.frames`: (n, 3) metres and n seconds, n >= 2, finite."""
    try:
        e, t = np.asarray(enu, float), np.asarray(times, float)
    except (TypeError, ValueError):
        raise ConfigError("window must be (positions (n, 3) in metres, times (n,) in seconds) of numbers") from None
    if e.ndim != 2 or e.shape[1] != 3 or t.shape != (len(e),) or len(e) < 2:
        raise ConfigError(f"window must be (positions (n, 3), times (n,)) with n >= 2, not positions "
                          f"{e.shape} and times {t.shape}")
    if not (np.isfinite(e).all() and np.isfinite(t).all()):
        raise ConfigError("window holds a NaN or an infinity")
    return e, t


__all__ = ["choice", "integer", "names", "table", "window"]
