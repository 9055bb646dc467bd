"""One deployment, one set of settings: every message says the settings it was made with.

The router's batches carry its layout (``Rlstm-Layout``: cuts, halo, origin, grid, tick); the nodes' alert
records and marks carry the layout and their service's settings (``Rlstm-Settings``: the alert minima and
thresholds, the probe, the look-aheads, the motion model, the learned predictor's weights, the radii and
spreads). Both headers are sealed (:mod:`.seal`). A member whose own settings differ refuses to go on with
one line naming each setting that differs (exit 2) -- a router with ``--halo 0`` under nodes with the
default halo, a node started with ``--min-h 100`` -- instead of writing alerts that differ from one
service's without a word.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json

from ..core.errors import ConfigError
from ..surveillance import predict

LAYOUT, SETTINGS = "Rlstm-Layout", "Rlstm-Settings"


def layout_settings(layout, origin, grid_m: float, tick_s: float) -> dict:
    """What the router's cut depends on, as JSON-ready values (floats as ``repr``: compared bit for bit)."""
    return {"cut_x": list(layout.cuts_x), "cut_y": list(layout.cuts_y), "halo": int(layout.halo),
            "origin": [repr(float(v)) for v in origin], "grid_m": repr(float(grid_m)), "tick": repr(float(tick_s))}


def _flat(prefix: str, value, out: dict) -> None:
    if dataclasses.is_dataclass(value):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        for k, v in value.items():
            _flat(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = value if isinstance(value, (str, int, bool)) or value is None else repr(value)


def parts(service) -> dict:
    """What a service's alerts depend on besides its input: its config, motion model, learned predictor (its
    weights), radii and spreads."""
    learned = None if service.learned is None else predict.describe(service.learned)
    return {"config": service.config, "motion": predict.describe(service.motion), "learned": learned,
            "radius": {k: r.to_dict() for k, r in service.radius.items()},
            "spread": {k: r.to_dict() for k, r in service.spread.items()}}


RUNS_ONLY = ("status_every_s", "live", "flush_after_s", "silent_after_s")   # settings no alert depends on


def service_settings(node) -> dict:
    """The node's layout and what its service's alerts depend on, one entry per setting (long ones as digests)."""
    out: dict = {}
    svc = parts(node.service)
    config = node.service.config
    _flat("", {"config": config}, out)
    for key in RUNS_ONLY:                                       # how it runs, not what it decides
        out.pop(f"config.{key}", None)
    unused = "spread" if config.probe == "radius" else "radius"      # the probe reads one of the two
    for key in ("motion", "learned", "radius", "spread"):
        if key == unused:
            continue
        text = json.dumps(svc[key], sort_keys=True, default=str)
        out[key] = text if len(text) <= 80 else hashlib.sha256(text.encode()).hexdigest()[:16]
    grid = node.service.tracks.grid
    return {**layout_settings(node.layout, grid.origin, node.service.config.tracks.grid_m,
                              node.service.config.tick_s), **out}


def header(settings: dict) -> str:
    return json.dumps(settings, sort_keys=True, separators=(",", ":"))


def differences(mine: dict, theirs: dict) -> list[str]:
    """``"name: theirs (here: mine)"`` for every setting that differs."""
    keys = sorted(set(mine) | set(theirs))
    return [f"{k} {theirs.get(k, '-')} (here {mine.get(k, '-')})" for k in keys if mine.get(k) != theirs.get(k)]


def check(mine: dict, headers: dict | None, name: str, who: str, what: str) -> None:
    """A ConfigError naming each setting in which the ``name`` header of a message from ``who`` differs from
    ``mine``; a message without it passes (its seal has been checked: it is this deployment's)."""
    text = (headers or {}).get(name)
    if text is None:
        return
    try:
        theirs = json.loads(text)
    except ValueError:
        raise ConfigError(f"{who}: its {name} header is not JSON") from None
    theirs = {k: v for k, v in theirs.items() if k in mine} if what == "layout" else theirs
    found = differences(mine, theirs)
    if found:
        raise ConfigError(f"{who} was started with other {what} settings: {'; '.join(found[:6])}"
                          f"{' ...' if len(found) > 6 else ''}; start every member of the deployment with the "
                          "same options")


__all__ = ["LAYOUT", "SETTINGS", "check", "differences", "header", "layout_settings", "parts", "service_settings"]
