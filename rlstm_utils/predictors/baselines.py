"""The motion models by name (:data:`PHYSICS`), and their chosen settings as a JSON file.

The models themselves: :mod:`.kinematics` (constant velocity, constant acceleration, a Kalman
filter) and :mod:`.imm` (the interacting-multiple-model tracker with turns).
"""
from __future__ import annotations

import json
from pathlib import Path

from ..core import validate
from .imm import IMM
from .kinematics import ConstantAcceleration, ConstantVelocity, KalmanCV

PHYSICS = {m.name: m for m in (ConstantVelocity, ConstantAcceleration, KalmanCV, IMM)}


def save(physics: dict, path, horizon: int) -> None:
    """The chosen settings of fitted motion models, as JSON."""
    Path(path).write_text(json.dumps({n: dict(params=m.params, horizon=horizon) for n, m in physics.items()},
                                     indent=1))


def load(path, names=None) -> dict:
    """Motion models with the settings :func:`save` wrote (optionally only ``names``; a name the
    file does not hold is a :class:`~rlstm_utils.core.errors.CheckpointError`, never silently skipped)."""
    from ..core.errors import CheckpointError

    where = f"motion-model settings {path}"
    try:
        saved = json.loads(Path(path).read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{where}: not JSON ({exc.msg}, line {exc.lineno} column {exc.colno})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{where}: cannot be read ({exc})") from None
    if not isinstance(saved, dict):
        raise CheckpointError(f"{where}: not a JSON object of motion models (what baselines.save writes)")
    missing = sorted(set(names or ()) - set(saved))
    if missing:
        raise CheckpointError(f"{where}: motion model(s) {missing} were not fitted for it (it has {sorted(saved)}); "
                              f"regenerate it with `make report`, or leave them out of --models / --predictor")
    out = {}
    for n, d in saved.items():
        if names is not None and n not in names:
            continue
        problem = _settings_problem(n, d)
        if problem:
            raise CheckpointError(f"{where}: the settings of {n!r} are not what baselines.save writes: {problem}")
        out[n] = PHYSICS[n](horizon=d["horizon"], **d["params"])
    return out


def _settings_problem(name: str, d) -> str:
    """Why ``d`` is not one motion model's saved settings ('' if it is)."""
    if name not in PHYSICS:
        return f"no motion model is called {name!r} (known: {sorted(PHYSICS)})"
    if not isinstance(d, dict) or not isinstance(d.get("params"), dict):
        return "expected an object with 'horizon' and 'params'"
    h = d.get("horizon")
    if not isinstance(h, int) or isinstance(h, bool) or h < 1:
        return f"'horizon' must be an integer >= 1, not {h!r}"
    want, have = set(PHYSICS[name].grid), set(d["params"])
    if have != want:
        return f"'params' has {sorted(have)}, expected {sorted(want)}"
    bad = [k for k, v in d["params"].items() if not validate.finite_number(v)]
    if bad:
        return f"'params' {bad} must be finite numbers"
    return next(filter(None, (validate.motion_setting_problem(name, k, v) for k, v in d["params"].items())), "")

