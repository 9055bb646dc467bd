"""The one list of predictors: name, label, colour, kind and family, defined once.

Tables, figures, ``evaluate`` and the chapters iterate over this registry
instead of repeating model names. ``kind`` is ``learned`` (a network) or
``motion`` (a motion model); ``family`` says where a predictor comes from:
``paper`` (the paper's networks), ``motion`` (what trackers in service use)
or ``beyond`` (this project's improvements, chapter 6 -- among them one motion
model, ``mix-motion``, the online mixture of the motion models alone).

>>> [e.name for e in entries(family="paper")]
['rlstm', 'lstm', 'bilstm', 'rnn', 'mlp']
>>> label("kf"), ordered(["cv", "rlstm", "zzz"])
('Kalman (CV)', ['rlstm', 'cv', 'zzz'])
"""
from __future__ import annotations

from dataclasses import dataclass

from ..core.errors import ConfigError


@dataclass(frozen=True)
class Entry:
    name: str      # short id used in files and on the command line
    label: str     # for tables and legends
    colour: str    # matplotlib colour
    kind: str      # "learned" or "motion"
    family: str    # "paper", "motion" or "beyond"
    online: bool = False   # retrains on each trajectory as it flies


_ENTRIES: dict[str, Entry] = {}


def register(entry: Entry) -> Entry:
    """Add ``entry`` (its position sets the order of tables and legends)."""
    if entry.kind not in ("learned", "motion"):
        raise ConfigError(f"predictor kind must be 'learned' or 'motion', not {entry.kind!r}")
    _ENTRIES[entry.name] = entry
    return entry


for _e in (
    Entry("rlstm", "RLSTM", "#d62728", "learned", "paper", online=True),
    Entry("lstm", "LSTM", "#1f77b4", "learned", "paper"),
    Entry("bilstm", "Bi-LSTM", "#9467bd", "learned", "paper"),
    Entry("rnn", "RNN", "#ff7f0e", "learned", "paper"),
    Entry("mlp", "MLP", "#8c564b", "learned", "paper"),
    Entry("mix", "Online mixture (ours)", "#000000", "learned", "beyond", online=True),
    Entry("res-rlstm", "Residual RLSTM", "#e377c2", "learned", "beyond", online=True),
    Entry("res-lstm", "Residual LSTM, frozen", "#f7b6d2", "learned", "beyond"),
    Entry("local-rlstm", "Local-frame RLSTM", "#aec7e8", "learned", "beyond", online=True),
    Entry("local-lstm", "Local-frame LSTM, frozen", "#c5b0d5", "learned", "beyond"),
    Entry("mix-motion", "Mixture of motion models", "#393b79", "motion", "beyond", online=True),
    Entry("lookahead", "Look-ahead network (ours)", "#e6550d", "learned", "beyond"),
    Entry("imm", "IMM (CV + turns)", "#bcbd22", "motion", "motion"),
    Entry("kf", "Kalman (CV)", "#2ca02c", "motion", "motion"),
    Entry("cv", "Const. velocity", "#17becf", "motion", "motion"),
    Entry("ca", "Const. accel.", "#7f7f7f", "motion", "motion"),
):
    register(_e)


def unregister(name: str) -> None:
    """Remove an entry (for tests and notebooks that try a predictor out)."""
    _ENTRIES.pop(name, None)


def get(name: str) -> Entry:
    try:
        return _ENTRIES[name]
    except KeyError:
        raise ConfigError(f"unknown predictor {name!r}; choose from {', '.join(_ENTRIES)}") from None


def entries(kind: str | None = None, family: str | None = None) -> list[Entry]:
    return [e for e in _ENTRIES.values() if (kind is None or e.kind == kind)
            and (family is None or e.family == family)]


def names(kind: str | None = None, family: str | None = None) -> list[str]:
    return [e.name for e in entries(kind, family)]


def label(name: str) -> str:
    return _ENTRIES[name].label if name in _ENTRIES else name


def colour(name: str, default: str = "gray") -> str:
    return _ENTRIES[name].colour if name in _ENTRIES else default


def kind(name: str) -> str:
    return get(name).kind


def ordered(models) -> list[str]:
    """``models`` in registry order; unknown names last, sorted."""
    models = set(models)
    return [n for n in _ENTRIES if n in models] + sorted(models - set(_ENTRIES))
