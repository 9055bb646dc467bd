"""Checkpoints: ``<name>.pt`` (a ``state_dict``) beside ``<name>.json`` (its config).

The JSON records the architecture, window, horizon, number of copies, the
seeds, the scaler and the git commit; :func:`load` rebuilds the ensemble with
``torch.load(..., weights_only=True)``, so a checkpoint never runs code.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import torch

from . import models, paths


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=paths.PROJECT_ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def save(model: models.Ensemble, path, seeds=(), scaler=None, **extra) -> Path:
    path = Path(path).with_suffix(".pt")
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), path)
    cfg = dict(model.config(), seeds=[int(s) for s in seeds], commit=git_commit(),
               scaler=scaler.to_dict() if scaler is not None else None, **extra)
    path.with_suffix(".json").write_text(json.dumps(cfg, indent=1))
    return path


def load(path):
    """Returns ``(model, config)``."""
    path = Path(path).with_suffix(".pt")
    cfg = json.loads(path.with_suffix(".json").read_text())
    model = models.build(cfg["arch"], n_copies=cfg["n_copies"], window=cfg["window"],
                         horizon=cfg["horizon"], n_features=cfg["n_features"], hidden=cfg["hidden"],
                         seeds=[0] * cfg["n_copies"])
    model.load_state_dict(torch.load(path, weights_only=True))
    return model, cfg
