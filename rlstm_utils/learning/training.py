"""Pretraining protocol of the paper (Alg. 1, lines 2-7; Sec. IV).

``epochs`` (e = 2) passes; in each, every training trajectory gets
``iters_per_traj`` (k = 300) Adam iterations; each iteration draws one random
start x and trains on one window (batch of one): points x..x+14 in, x+15 and
x+16 as targets, loss alpha of eq. (12) on normalised coordinates.

All ``E`` copies (repeats) take each step together. Copy k's randomness --
its initial weights, its order of trajectories in each epoch, its window
starts -- comes from its own seed only, so it trains exactly as it would
alone (``tests/test_training.py``).
"""
from __future__ import annotations

import sys
import time

import numpy as np
import torch
from tqdm import tqdm

from ..core.config import TrainConfig
from ..core.errors import ConfigError
from ..data.normalise import as_windows
from ..data.windows import first_step
from . import fast, models, native


def resolve_backend(backend: str) -> str:
    """``auto`` -> ``native`` when the C kernels build here, else ``torch``.

    ``native``: the compiled loop (:mod:`native`); ``torch``: hand-written
    backward in PyTorch (:mod:`fast`); ``autograd``: the readable reference.
    All three compute the same numbers (tests); they differ in speed.
    """
    if backend == "auto":
        return "native" if native.available() else "torch"
    if backend not in ("native", "torch", "autograd"):
        raise ConfigError(f"unknown backend {backend!r}; choose from auto, native, torch, autograd")
    if backend == "native" and not native.available():
        raise ConfigError("native kernels are not available on this machine (no C compiler?)")
    return backend


def schedule(n_windows, seed: int, cfg: TrainConfig) -> np.ndarray:
    """Windows one copy trains on, in order, as indices into all training windows.

    ``n_windows[j]``: how many full windows trajectory j has (n_j - 16 for
    window 15, horizon 2). Returns (epochs * n_traj * iters_per_traj,) int64.
    Trajectory order is shuffled per epoch; within a trajectory the start is
    uniform over its windows.
    """
    n_windows = np.asarray(n_windows)
    if (n_windows < 1).any():
        raise ValueError(f"training trajectories need >= {first_step(cfg.window, cfg.horizon)} points")
    offsets = np.concatenate([[0], np.cumsum(n_windows)[:-1]])
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(cfg.epochs):
        epoch = []
        for j in rng.permutation(len(n_windows)):
            starts = np.floor(rng.random(cfg.iters_per_traj) * n_windows[j]).astype(np.int64)
            epoch.append(offsets[j] + starts)
        if cfg.order == "shuffled":       # the same windows, no trajectory's block last
            epoch = [rng.permutation(np.concatenate(epoch))]
        out += epoch
    return np.concatenate(out)


def pretrain(model: models.Ensemble, trajectories, seeds, cfg: TrainConfig = TrainConfig(),
             backend: str = "auto", progress: bool = True, desc: str = "", threads: int | None = None):
    """Train every copy of ``model`` in lockstep; copy k uses ``seeds[k]``.

    ``trajectories``: list of :class:`~rlstm_utils.data.normalise.TrajectoryWindows`
    (or of (n_i, 3) arrays already normalised).
    Returns ``(losses, seconds)``: losses (n_steps, E) float32.
    """
    backend = resolve_backend(backend)
    wins = [as_windows(t, cfg.window, cfg.horizon) for t in trajectories]
    full = np.ascontiguousarray(np.concatenate([w.Z[:w.n_train_windows] for w in wins]), np.float32)
    span = cfg.window + cfg.horizon
    ids = np.stack([schedule([w.n_train_windows for w in wins], s, cfg) for s in seeds], 1)
    rows, windows_t = full.reshape(-1, full.shape[-1]), torch.as_tensor(full)
    opt = fast.FlatAdam(model.flat, cfg.lr)
    losses = np.empty((len(ids), model.n_copies), np.float32)
    resets = np.zeros(model.n_copies, np.int64)
    t0 = time.perf_counter()
    chunk = cfg.iters_per_traj if backend == "native" else 1
    bar = tqdm(total=len(ids), desc=desc or f"pretrain {model.arch}", disable=not progress,
               mininterval=10.0, file=sys.stdout)
    guarded, bad = cfg.clip > 0, torch.zeros(model.n_copies, dtype=torch.bool)
    snapshot = model.flat.detach().clone() if guarded else None
    for s in range(0, len(ids), chunk):
        if backend == "native":
            flags = np.zeros(model.n_copies, np.int32)
            losses[s:s + chunk] = native.train(model, opt, rows, ids[s:s + chunk] * span, threads, cfg.clip, flags)
            bad |= torch.as_tensor(flags > 0)
        else:
            step = fast.loss_and_grad if backend == "torch" else fast.autograd_loss_and_grad
            win = windows_t[torch.as_tensor(ids[s])].unsqueeze(1)          # (E, 1, w + h, 3)
            loss = step(model, win[:, :, :cfg.window], win[:, :, cfg.window:])
            losses[s] = loss.numpy()
            fast.guarded_step(opt, loss, cfg.clip, bad) if guarded else opt.step()
        if guarded and (s + chunk) % cfg.iters_per_traj == 0:           # after each trajectory's block
            resets += _rollback(model, opt, snapshot, bad, losses[max(0, s + chunk - cfg.iters_per_traj):s + chunk])
            snapshot = model.flat.detach().clone()
        bar.update(min(chunk, len(ids) - s))
    bar.close()
    model.resets = resets        # guard rollbacks per copy (all 0 unless cfg.clip > 0)
    return losses, time.perf_counter() - t0


def _rollback(model, opt, snapshot, bad: torch.Tensor, losses: np.ndarray) -> np.ndarray:
    """Copies that diverged since ``snapshot`` go back to it, with fresh Adam state."""
    with torch.no_grad():
        finite = torch.isfinite(model.flat).all(1)
    broken = (bad | ~finite).numpy() | (np.nan_to_num(losses, nan=np.inf).max(0) > fast.LOSS_LIMIT)
    if broken.any():
        fast.reset_copies(model.flat.data, opt, snapshot, np.flatnonzero(broken))
    bad[:] = False
    return broken.astype(np.int64)


def smooth(losses: np.ndarray, n: int = 300) -> np.ndarray:
    """Running mean over ``n`` iterations (one trajectory's worth), for loss curves."""
    if len(losses) < n:
        return losses
    c = np.cumsum(np.insert(losses, 0, 0, axis=0), axis=0)
    return (c[n:] - c[:-n]) / n


def pretrain_all(archs, trajectories, seeds, cfg: TrainConfig = TrainConfig(), progress: bool = True,
                 backend: str = "auto"):
    """Build and pretrain every architecture in ``archs`` (one copy per seed).

    Returns {arch: (model, losses (n_steps, E), seconds)}.
    """
    out = {}
    for arch in archs:
        model = models.build(arch, n_copies=len(seeds), seeds=seeds, window=cfg.window,
                             horizon=cfg.horizon)
        losses, secs = pretrain(model, trajectories, seeds, cfg, backend=backend, progress=progress)
        out[arch] = (model, losses, secs)
    return out
