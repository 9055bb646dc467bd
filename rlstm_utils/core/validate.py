"""Every command-line option and every notebook parameter, checked in one place.

:func:`check_parameters` checks notebook parameters by name (the first code
cell after ``parameters`` in each chapter calls :func:`check_notebook` with its
namespace); :func:`check_options` checks the parsed options of a command
(:func:`rlstm_utils.cli.main` calls it before the command runs). A bad value is
a :class:`~rlstm_utils.core.errors.ConfigError` naming the parameter or option and
the values allowed, so it ends as one line and exit status 2, never as an error
deep in library code. The configs (:mod:`rlstm_utils.core.config`) check their own
values again when they are made.

>>> check_parameters(window=0, lr=0.01, dataset="uav-sim")
>>> check_parameters(window="abc")
Traceback (most recent call last):
...
rlstm_utils.core.errors.ConfigError: parameter 'window' must be an integer >= 0 (0: the profile's value), not 'abc'
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

from .errors import ConfigError


@dataclass(frozen=True)
class Rule:
    """What a value may be: ``kind`` int, float, bool, str, choice, names (comma-separated
    choices) or seconds (comma-separated distinct numbers, each within the bounds); ``lo`` / ``hi``
    bounds (``lo_open``: strictly above ``lo``); ``pattern``: what a str must match; ``special``: values
    allowed besides (0 or -1 meaning "the default", ``None`` "not given"); ``text``: the message."""

    kind: str
    text: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple = ()
    special: tuple = ()
    pattern: str | None = None      # a str must match it whole (re.fullmatch)

    def ok(self, v) -> bool:
        if any(v is s or (type(v) is type(s) and v == s) for s in self.special):
            return True
        if self.kind == "bool":
            return isinstance(v, bool)
        if self.kind == "str":
            return isinstance(v, str) and (self.pattern is None or re.fullmatch(self.pattern, v) is not None)
        if self.kind == "choice":
            return isinstance(v, str) and v in self.choices
        if self.kind == "names":
            names = [n.strip() for n in v.split(",")] if isinstance(v, str) else []
            return bool(names) and all(n in self.choices for n in names)
        if self.kind == "seconds":
            values = _numbers(v)
            return bool(values) and len(set(values)) == len(values) and all(self._in_range(x) for x in values)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return False
        if self.kind == "int" and not isinstance(v, int):
            return False
        return self._in_range(v)

    def _in_range(self, v) -> bool:
        if not math.isfinite(v):
            return False
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        return self.hi is None or v <= self.hi


def _numbers(text) -> list:
    """The comma-separated numbers of ``text``, or the numbers of a tuple or list ([] if it is neither or a part
    is no number)."""
    if isinstance(text, (tuple, list)):
        return [float(v) for v in text] if all(map(finite_number, text)) else []
    if not isinstance(text, str):
        return []
    try:
        return [float(part) for part in text.split(",")]
    except ValueError:
        return []


def finite_number(x) -> bool:
    """A real number that is finite (an int or a float, not a bool, NaN or an infinity)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _int(lo, text=None, **kw) -> Rule:
    return Rule("int", text or f"an integer >= {lo}", lo=lo, **kw)


def _pos(text="a number > 0", **kw) -> Rule:
    return Rule("float", text, lo=0, lo_open=True, **kw)


MAX_HORIZON_S = 300.0            # look-ahead seconds: follow --horizons, the probe's longest look-ahead
# evaluate --horizons: look-ahead seconds 0 < tau <= 10 minutes (beyond that a prediction from a 15-report
# window says little, and every held-out piece of flight is shorter than the look-ahead)
MAX_EVAL_HORIZON_S = 600.0
HORIZONS = Rule("seconds", f"comma-separated look-ahead seconds, each > 0 and <= {MAX_EVAL_HORIZON_S:g}, "
                           f"none twice (e.g. 10,30,60,120)", lo=0, lo_open=True, hi=MAX_EVAL_HORIZON_S,
                special=(None,))


def horizons(text: str) -> tuple[float, ...]:
    """``evaluate --horizons`` as sorted seconds; a ConfigError naming the option and the range otherwise.

    >>> horizons("30, 10")
    (10.0, 30.0)
    >>> horizons("1e308")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rlstm_utils.core.errors.ConfigError: --horizons must be ... each > 0 and <= 600, ... not '1e308'
    """
    if text is None or not HORIZONS.ok(text):
        raise ConfigError(f"--horizons must be {HORIZONS.text}, not {text!r}")
    return tuple(sorted(_numbers(text)))

# the meaningful range of each motion-model setting (cv, ca: m; kf, imm: q, r; imm: omega, p_switch), so that
# a settings file or a caller cannot give a negative variance, a line through one point or an overflow
MOTION_SETTINGS = {
    "m": Rule("int", "an integer from 2 to 32 (the points a line is fitted through)", lo=2, hi=32),
    "q_h": _pos("a process-noise density > 0 and <= 10,000 m^2/s^3", hi=1e4),
    "q_v": _pos("a process-noise density > 0 and <= 10,000 m^2/s^3", hi=1e4),
    "r_h": _pos("a measurement variance > 0 and <= 1,000,000 m^2", hi=1e6),
    "r_v": _pos("a measurement variance > 0 and <= 1,000,000 m^2", hi=1e6),
    "omega": _pos("a turn rate > 0 and <= 1 rad/s", hi=1.0),
    "p_switch": Rule("float", "a probability in [0, 1]", lo=0, hi=1),
}


def motion_setting_problem(model: str, key: str, value) -> str:
    """Why ``value`` is not a meaningful setting ``key`` of motion model ``model`` ('' if it is)."""
    rule = MOTION_SETTINGS.get(key)
    if rule is None:
        return "" if finite_number(value) else f"{key!r} must be a finite number, not {value!r}"
    if model == "ca" and key == "m" and rule.ok(value) and value < 3:
        return f"'m' of ca must be an integer from 3 to 32 (a parabola needs 3 points), not {value!r}"
    return "" if rule.ok(value) else f"{key!r} must be {rule.text}, not {value!r}"


def _choice(choices, **kw) -> Rule:
    return Rule("choice", "one of " + ", ".join(map(str, choices)), choices=tuple(choices), **kw)


def _rules() -> dict:
    from . import paths, profiles
    from .config import ARCHS

    profile_value = "(0: the profile's value)"
    return {
        "dataset": _choice(paths.DATASETS),
        "profile": _choice(profiles.PROFILES),
        "seed": _int(0),
        "max_alt_m": _pos(), "max_gs_kt": _pos(), "max_gap_s": _pos(), "max_speed_ms": _pos(),
        "max_vrate_ms": _pos(),
        "thin_every": _int(1, "an integer >= 1 (-1: 2 for adsb-real, 1 for uav-sim)", special=(-1,)),
        "min_points": _int(2),
        "max_points": _int(2),
        "data_root": Rule("str", "a folder path (empty: the project's)"),
        "reports_root": Rule("str", "a folder path (empty: the project's)"),
        "normalisation": _choice(("train", "history")),
        "epochs": _int(0, f"an integer >= 0 {profile_value}"),
        "iters_per_traj": _int(0, f"an integer >= 0 {profile_value}"),
        "repeats": _int(0, f"an integer >= 0 {profile_value}"),
        "online_iters": _int(0, f"an integer >= 0 {profile_value}"),
        "window": _int(0, f"an integer >= 0 {profile_value}"),
        "lr": Rule("float", f"a number >= 0 {profile_value}", lo=0),
        "archs": Rule("names", "comma-separated names from " + ",".join(ARCHS), choices=ARCHS),
        "carry": Rule("bool", "True or False"),
        "ablation_reset": Rule("bool", "True or False"),
        "broadcast_interval_s": _pos("a number of seconds > 0"),
        "budget_repeats": _int(0, "an integer >= 0 (0: every repeat)"),
        "level": Rule("float", "a number >= 0 and < 1 (0: bare separation minima)", lo=0, hi=0.999999),
    }


def check_parameters(**params) -> None:
    """Check notebook parameters by name; a bad one is a ConfigError naming it and the values
    allowed. Names this module does not know (the rest of a notebook's namespace) are ignored."""
    rules = _rules()
    for name, value in params.items():
        rule = rules.get(name)
        if rule is not None and not rule.ok(value):
            raise ConfigError(f"parameter '{name}' must be {rule.text}, not {value!r}")
    if "min_points" in params and "max_points" in params and params["max_points"] < params["min_points"]:
        raise ConfigError(f"parameter 'max_points' ({params['max_points']}) must be >= "
                          f"'min_points' ({params['min_points']})")


def check_notebook(namespace: dict) -> None:
    """:func:`check_parameters` on every known parameter in a notebook's ``globals()``."""
    names = _rules()
    check_parameters(**{k: v for k, v in namespace.items() if k in names})


# -- command-line options -------------------------------------------------------------------------

_GIVEN = (None,)        # an option left out


def _option_rules() -> dict:
    """{command: {argparse dest: Rule}}: every option of every command with a range."""
    evaluate = {
        "online_iters": _int(1), "repeats": _int(1, "an integer >= 1 (left out: every copy)", special=_GIVEN),
        "thin_every": _int(1),
        "partition_flights": _int(1, "an integer >= 1 (left out: 50)", special=_GIVEN),
        "workers": _int(1, "an integer >= 1 (left out: 2)", special=_GIVEN, hi=256),
        "horizons": HORIZONS,
    }
    rules = {
        "evaluate": evaluate,
        "sweep": evaluate,        # the base settings; each swept value is checked by option_rule
        "simulate": {"seed": _int(0), "n_trajectories": _int(1, hi=100_000)},
        "report": {"jobs": _int(1, hi=64)},
    }
    # follow's and nodes' settings are checked by their configs (core.settings): the run's, the service's, its
    # tracks' and alerts' (surveillance.runner.RunConfig, surveillance.setup.FollowConfig, ...), the deployment's
    # layout and its roles' (nodes.layout.LayoutConfig, nodes.router.RouterConfig, nodes.node.NodeConfig)
    return rules


def option_rule(command: str, dest: str) -> Rule | None:
    """The rule of option ``dest`` of ``command`` (None: no range to check); ``sweep`` checks each
    value of its grid with ``evaluate``'s rules, so a swept value has the range of the option."""
    return _option_rules().get(command, {}).get(dest)


# output paths: (dest, "file" or "folder")
_OUTPUTS = {
    "simulate": (("out", "file"), ("sbs", "file")),
    "report": (("out", "folder"), ("data_root", "folder")),
    "index": (("out", "folder"),),
    "sbs": (("out", "file"),),
    "follow": (("alerts", "file"), ("status", "file"), ("calibration", "file")),
    "nodes": (("alerts", "file"), ("calibration", "file")),     # --status: a file (node) or a folder (local)
    # evaluate's and sweep's --out: rlstm_utils.studies.results_folder.check (it also refuses earlier results)
}


# input files that must exist before a command starts its work (others are checked by their readers)
_INPUTS = {"follow": ("replay", "motion_params"), "nodes": ("replay", "motion_params")}

# every path a command reads: no output may be one of them (a typo must not overwrite the data)
_READS = {"follow": ("replay", "motion_params"), "nodes": ("replay", "motion_params"), "sbs": ("data",),
          "evaluate": ("data", "checkpoint"), "sweep": ("data",)}
# outputs checked elsewhere that must still differ from the inputs and from each other
_OTHER_OUTPUTS = {"evaluate": ("out",), "sweep": ("out",)}


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def check_options(command: str, options: dict) -> None:
    """Check the parsed options (``vars(args)``) of ``command``: ranges and output paths."""
    for dest, rule in _option_rules().get(command, {}).items():
        if dest in options and not rule.ok(options[dest]):
            raise ConfigError(f"{_flag(dest)} must be {rule.text}, not {options[dest]!r}")
    for dest in _INPUTS.get(command, ()):
        path = options.get(dest)
        if path is not None and not Path(path).is_file():
            raise ConfigError(f"{_flag(dest)} {path}: " + ("no such file" if not Path(path).exists() else "not a file"))
    for dest, kind in _OUTPUTS.get(command, ()):
        path = options.get(dest)
        if path is not None and str(path) != "-":
            check_output_path(_flag(dest), Path(path), kind)
    check_distinct(command, options)


def _given(options: dict, dests) -> list:
    return [(d, Path(options[d])) for d in dests if isinstance(options.get(d), (str, Path)) and str(options[d]) != "-"]


def check_distinct(command: str, options: dict) -> None:
    """No output of ``command`` is one of its inputs or another of its outputs (``-``, stdout, aside):
    ``follow --replay f --alerts f`` would empty the feed before reading it."""
    reads = _given(options, _READS.get(command, ()))
    writes = _given(options, [d for d, _ in _OUTPUTS.get(command, ())] + list(_OTHER_OUTPUTS.get(command, ())))
    for i, (dest, path) in enumerate(writes):
        for other, q in reads + writes[:i]:
            if other != dest and _same(path, q):
                raise ConfigError(f"{_flag(dest)} {path} is also {_flag(other)}: it would be overwritten; "
                                  f"give another path")


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def check_output_path(label: str, path: Path, kind: str = "file") -> None:
    """An output ``path`` (a ``file`` or a ``folder``) that can be written: not the other kind,
    not under a file, in a folder that exists or can be made and is writable."""
    if kind == "file" and path.is_dir():
        raise ConfigError(f"{label} {path} is a folder; give a file name")
    if kind == "folder" and path.exists() and not path.is_dir():
        raise ConfigError(f"{label} {path} is a file; give a folder")
    for p in path.parents:
        if p.exists() and not p.is_dir():
            raise ConfigError(f"{label} {path} is under {p}, which is a file")
    existing = next((p for p in (path, *path.parents) if p.exists()), None)
    if existing is not None and existing.is_dir() and not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"{label} {path}: {existing} is not writable")
    if existing is not None and existing.is_file() and not os.access(existing, os.W_OK):
        raise ConfigError(f"{label} {path} is not writable")
