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

import dataclasses

from .errors import ConfigError


def setting(default, *, rule=None, option: str | None = None, help: str = "",  # noqa: A002  (argparse's name)
            metavar: str | None = None):
    """A dataclass field: ``default``, the :class:`~rlstm_utils.core.validate.Rule` its values obey, the
    command-line ``option`` that sets it (None: none), that option's ``help`` (``%(default)g`` shows the
    default) and ``metavar``."""
    return dataclasses.field(default=default, metadata={"rule": rule, "option": option, "help": help,
                                                        "metavar": metavar})


def _fields(cls) -> dict:
    return {f.name: f for f in dataclasses.fields(cls)}


def options(cls) -> dict:
    """``{argparse dest: field}`` of every field of ``cls`` set by an option."""
    return {f.metadata["option"].lstrip("-").replace("-", "_"): f for f in dataclasses.fields(cls)
            if f.metadata.get("option")}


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


def add_options(parser, cls) -> None:
    """Add to ``parser`` the option of every field of ``cls`` that has one, with its type, default and help."""
    for dest, f in options(cls).items():
        parser.add_argument(f.metadata["option"], dest=dest, type=type(f.default), default=f.default,
                            help=f.metadata["help"], metavar=f.metadata.get("metavar"))


def from_args(cls, args, **more):
    """``cls`` from parsed options (an argparse namespace or a dict) and ``more`` fields; a ConfigError in one
    line naming the option when a value is out of range or the values do not fit together."""
    given = vars(args) if not isinstance(args, dict) else args
    values = {f.name: given[dest] for dest, f in options(cls).items() if dest in given}
    values.update(more)
    found = problems(cls, values, option_label(cls))
    if found:
        raise ConfigError(found[0])
    return cls(**values)


__all__ = ["add_options", "check", "from_args", "option_label", "options", "problems", "setting"]
