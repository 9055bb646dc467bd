"""Settings: a config field that is the one home of a setting -- its default, range, command-line option and help.

A frozen config declares each setting once with :func:`setting`; from there the command line takes its
option (:func:`add_options`, default and help included), the checks take its range (:func:`problems`: one
line naming the option on the command line, the field in code), and :func:`from_args` is the one bridge from
parsed options to the typed config. A config may add checks across its fields as a ``cross_checks(values,
label)`` static method returning messages.

>>> from dataclasses import dataclass
>>> from rlstm_utils.core.validate import Rule
>>> @dataclass(frozen=True)
... class Demo:
...     rate: float = setting(0.5, rule=Rule("float", "a number >= 0", lo=0), option="--rate", help="a rate")
...     def __post_init__(self):
...         check(self)
>>> Demo(rate=-1)
Traceback (most recent call last):
...
rlstm_utils.core.errors.ConfigError: Demo: rate must be a number >= 0, not -1
"""
from __future__ import annotations

import argparse
import dataclasses

from .errors import ConfigError


def setting(default, *, rule=None, option: str | None = None, help: str = "",  # noqa: A002  (argparse's name)
            metavar: str | None = None, parse=None, choices=None, flag: bool = False):
    """A dataclass field: ``default``, the :class:`~rlstm_utils.core.validate.Rule` its values obey, the
    command-line ``option`` that sets it (None: none), that option's ``help`` (``%(default)g`` shows the
    default), ``metavar``, ``parse`` (text -> value; default the default's type), ``choices`` and ``flag`` (an
    option without a value that sets True)."""
    return dataclasses.field(default=default, metadata={"rule": rule, "option": option, "help": help,
                                                        "metavar": metavar, "parse": parse, "choices": choices,
                                                        "flag": flag})


def _fields(cls) -> dict:
    return {f.name: f for f in dataclasses.fields(cls)}


def dest(f) -> str:
    """The argparse destination of field ``f``'s option (``--min-h``: ``min_h``)."""
    return f.metadata["option"].lstrip("-").replace("-", "_")


def options(cls, only=None) -> dict:
    """``{argparse dest: field}`` of every field of ``cls`` set by an option (``only``: these field names)."""
    return {dest(f): f for f in dataclasses.fields(cls)
            if f.metadata.get("option") and (only is None or f.name in only)}


def problems(cls, values: dict, label=str) -> list[str]:
    """What is wrong with ``values`` (``{field name: value}``) for ``cls``, each message naming the setting by
    ``label(field name)``; ranges first, then the config's own ``cross_checks``."""
    out = []
    for name, f in _fields(cls).items():
        rule = f.metadata.get("rule")
        if rule is not None and name in values and not rule.ok(values[name]):
            out.append(f"{label(name)} must be {rule.text}, not {values[name]!r}")
    if not out and hasattr(cls, "cross_checks"):
        out += cls.cross_checks({**{n: f.default for n, f in _fields(cls).items()}, **values}, label)
    return out


def check(cfg) -> None:
    """For ``__post_init__``: a ConfigError naming the first field of ``cfg`` that is out of its range."""
    found = problems(type(cfg), {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)})
    if found:
        raise ConfigError(f"{type(cfg).__name__}: {found[0]}")


def option_label(cls):
    """``label`` for :func:`problems` that names a field by its command-line option."""
    fields = _fields(cls)
    return lambda name: fields[name].metadata.get("option") or name


def add_options(parser, cls, only=None) -> None:
    """Add to ``parser`` the option of every field of ``cls`` that has one (``only``: of these field names), with
    its type, default and help."""
    for name, f in options(cls, only).items():
        m = f.metadata
        if m.get("flag"):
            parser.add_argument(m["option"], dest=name, action="store_true", help=m["help"])
            continue
        parse = m.get("parse") or (str if f.default is None else type(f.default))
        parser.add_argument(m["option"], dest=name, type=parse, default=f.default, help=m["help"],
                            metavar=m.get("metavar"), choices=m.get("choices"))


def from_args(cls, given: dict, **more):
    """``cls`` from parsed options (``{argparse dest: value}``, e.g. ``vars(args)``) and ``more`` fields; a
    ConfigError in one line naming the option when a value is out of range or the values do not fit together."""
    values = {f.name: given[name] for name, f in options(cls).items() if name in given}
    values.update(more)
    found = problems(cls, values, option_label(cls))
    if found:
        raise ConfigError(found[0])
    return cls(**values)


# -- text to value, for an option's ``parse``: a bad text is one line naming what was expected

def seconds_list(text: str, hi: float) -> tuple[float, ...]:
    """``10,20,30``: comma-separated seconds, each > 0 and <= ``hi``."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated seconds, not {text!r}") from None
    if not values or not all(0 < v <= hi for v in values):
        raise argparse.ArgumentTypeError(f"horizons must be seconds > 0 and <= {hi:g}, not {text!r}")
    return values


def lat_lon(text: str) -> tuple[float, float]:
    """``LAT,LON`` in degrees."""
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, not {text!r}") from None
    if not (abs(lat) <= 90 and abs(lon) <= 180):
        raise argparse.ArgumentTypeError(f"LAT must be in [-90, 90] and LON in [-180, 180], not {text!r}")
    return lat, lon


def seconds_or_off(text: str) -> float | None:
    """Seconds (0 or more), or ``off`` (None)."""
    if text.strip().lower() == "off":
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected seconds >= 0 or 'off', not {text!r}")
    return value


__all__ = ["add_options", "check", "dest", "from_args", "lat_lon", "option_label", "options", "problems",
           "seconds_list", "seconds_or_off", "setting"]
