"""Checkpoints: ``<name>.pt`` (a ``state_dict``) beside ``<name>.json`` (its config).

The JSON records the architecture, window, horizon, number of copies, the
seeds, the scaler, the git commit and the ``sha256`` of the ``.pt`` file;
:func:`load` checks that hash, the keys and shapes of the weights and the
scaler, and rebuilds the ensemble with ``torch.load(..., weights_only=True)``,
so a checkpoint never runs code. Whatever is wrong with a checkpoint (missing,
truncated, garbled, edited, another hidden size) is a :class:`CheckpointError`
naming the file, never a torch or json traceback.
"""
from __future__ import annotations

import hashlib
import json
import logging
import pickle
import subprocess
import zipfile
from pathlib import Path

import torch

from ..core import errors, paths, validate
from . import models

log = logging.getLogger(__name__)

LOAD_ERRORS = (RuntimeError, EOFError, OSError, ValueError, TypeError, KeyError, IndexError, AttributeError,
               pickle.UnpicklingError, zipfile.BadZipFile)   # what torch.load raises on damaged files
ARCH_KEYS = ("arch", "n_copies", "window", "horizon", "n_features", "hidden")


class CheckpointError(errors.CheckpointError):
    """A checkpoint or scaler that cannot be used, with the file it came from."""

    def __init__(self, message: str, *, file=None):
        self.file = file
        super().__init__(f"{message} (file {file})" if file is not None else message)


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=paths.PROJECT_ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def sha256(path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save(model: models.Ensemble, path, seeds=(), scaler=None, **extra) -> Path:
    """Write ``<path>.pt`` and ``<path>.json`` (with the ``.pt``'s sha256); returns the ``.pt`` path."""
    path = Path(path).with_suffix(".pt")
    path.parent.mkdir(parents=True, exist_ok=True)
    paths.write_atomic(path, lambda tmp: torch.save(model.state_dict(), tmp))
    cfg = dict(model.config(), seeds=[int(s) for s in seeds], commit=git_commit(),
               scaler=scaler.to_dict() if scaler is not None else None, sha256=sha256(path), **extra)
    paths.write_atomic(path.with_suffix(".json"), lambda tmp: tmp.write_text(json.dumps(cfg, indent=1)))
    return path


def validate_scaler(d: dict, file=None) -> dict:
    """Check a scaler's saved form (``train``: three finite means and stds > 0; ``history``:
    finite floors > 0). Returns ``d``; raises :class:`CheckpointError` naming ``file``.

    >>> validate_scaler({"kind": "train", "mean": [36, 120, 50], "std": [0.1, 0.1, 0]})
    Traceback (most recent call last):
    ...
    rlstm_utils.learning.checkpoints.CheckpointError: scaler: std must be three finite numbers > 0, not [0.1, 0.1, 0]
    """
    if not isinstance(d, dict):
        raise CheckpointError(f"scaler: expected a JSON object, not {type(d).__name__}", file=file)
    kind = d.get("kind", "train")
    if kind == "history":
        for key in ("floor_m", "floor_alt_m"):
            if key in d and not (validate.finite_number(d[key]) and d[key] > 0):
                raise CheckpointError(f"scaler: {key} must be a finite number > 0, not {d[key]!r}", file=file)
        return d
    if kind != "train":
        raise CheckpointError(f"scaler: unknown kind {kind!r} (expected 'train' or 'history')", file=file)
    for key in ("mean", "std"):
        v = d.get(key)
        ok = isinstance(v, list) and len(v) == 3 and all(validate.finite_number(x) for x in v)
        if not ok or (key == "std" and min(v) <= 0):
            rule = "finite numbers > 0" if key == "std" else "finite numbers"
            raise CheckpointError(f"scaler: {key} must be three {rule}, not {v!r}", file=file)
    return d


def load_scaler(path):
    """``scaler.json`` as a normalisation frame, validated (see :func:`validate_scaler`)."""
    from ..data import normalise

    path = Path(path)
    return normalise.from_dict(validate_scaler(_read_json(path), file=path))


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise CheckpointError("checkpoint file not found", file=path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"unreadable or damaged JSON ({exc})", file=path) from None
    if not isinstance(d, dict):
        raise CheckpointError(f"expected a JSON object, not {type(d).__name__}", file=path)
    return d


def _check_config(cfg: dict, file: Path) -> None:
    absent = [k for k in ARCH_KEYS if k not in cfg]
    if absent:
        raise CheckpointError(f"missing key(s) {absent}", file=file)
    for k in ARCH_KEYS[1:]:
        if not (isinstance(cfg[k], int) and not isinstance(cfg[k], bool) and cfg[k] > 0):
            raise CheckpointError(f"{k} must be a positive integer, not {cfg[k]!r}", file=file)
    if cfg.get("scaler") is not None:
        validate_scaler(cfg["scaler"], file=file)


def _check_hash(cfg: dict, pt: Path, js: Path) -> None:
    want = cfg.get("sha256")
    if want is None:
        log.warning("%s has no content hash (saved by an older version): its weights cannot be verified", js)
    elif sha256(pt) != want:
        raise CheckpointError(f"content hash differs from the one recorded in {js.name}: "
                              f"the weights were changed or damaged", file=pt)


def _read_state(pt: Path) -> dict:
    try:
        state = torch.load(pt, weights_only=True, map_location="cpu")
    except LOAD_ERRORS as exc:
        raise CheckpointError(f"unreadable or damaged weights ({type(exc).__name__}: {exc})", file=pt) from None
    if not isinstance(state, dict):
        raise CheckpointError("not a state_dict", file=pt)
    return state


def _check_state(state: dict, model: models.Ensemble, pt: Path) -> None:
    want = model.state_dict()
    missing, extra = sorted(set(want) - set(state)), sorted(set(state) - set(want))
    if missing or extra:
        raise CheckpointError(f"weights do not match the architecture: missing {missing}, unexpected {extra}",
                              file=pt)
    for k, v in want.items():
        got = state[k]
        if not isinstance(got, torch.Tensor) or got.shape != v.shape:
            shape = tuple(got.shape) if isinstance(got, torch.Tensor) else type(got).__name__
            raise CheckpointError(f"weights {k!r} have shape {shape}, the config ({pt.with_suffix('.json').name}: "
                                  f"hidden size, window...) needs {tuple(v.shape)}", file=pt)
        if not torch.isfinite(got).all():
            raise CheckpointError(f"weights {k!r} hold non-finite values", file=pt)


def load(path):
    """Returns ``(model, config)``; raises :class:`CheckpointError` for any damaged or mismatched file."""
    pt = Path(path).with_suffix(".pt")
    js = pt.with_suffix(".json")
    cfg = _read_json(js)
    _check_config(cfg, js)
    if not pt.is_file():
        raise CheckpointError("checkpoint weights not found", file=pt)
    _check_hash(cfg, pt, js)
    try:
        model = models.build(cfg["arch"], n_copies=cfg["n_copies"], window=cfg["window"],
                             horizon=cfg["horizon"], n_features=cfg["n_features"], hidden=cfg["hidden"],
                             seeds=[0] * cfg["n_copies"])
    except (ValueError, TypeError, RuntimeError) as exc:
        raise CheckpointError(f"cannot build the model the config describes: {exc}", file=js) from None
    state = _read_state(pt)
    _check_state(state, model, pt)
    model.load_state_dict(state)
    return model, cfg


__all__ = ["CheckpointError", "load", "load_scaler", "save", "sha256", "validate_scaler"]
