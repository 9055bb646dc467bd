"""RLSTM: the online recurrent training-prediction loop (Alg. 1, lines 8-17).

Every test trajectory starts from a copy of the pretrained LSTM of its
repeat. When point t arrives (t >= window + horizon = 17):

1. train ``k`` Adam iterations, each on one window drawn at random from
   points 1..t, continuing from the previous step's weights
   (``carry=False`` resets to the pretrained weights at every step: an ablation);
2. predict points t+1 and t+2 from the last ``window`` points.

All (repeat x trajectory) copies advance together through the ensemble
dimension; a copy whose trajectory has ended leaves the ensemble, so short
trajectories never stall long ones. Copy (r, j) draws its windows from
``numpy.random.default_rng([seeds[r], j])`` only, so it behaves the same
alone or in a group.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from ..core.config import OnlineConfig
from ..data.normalise import as_windows
from ..data.windows import first_step
from . import fast, models, native
from .training import resolve_backend


@dataclass
class OnlineResult:
    """Predictions and timings of one lockstep run.

    ``predictions[(r, j)]``: (n_steps_j, horizon, 3) normalised predictions made
    at t = 17 .. n_j - horizon; ``before[(r, j)]`` the same from the weights
    before that step's retraining (when recorded); ``step_seconds``: one row
    per lockstep step (t, active copies, seconds for retrain + predict).
    """

    predictions: dict
    before: dict
    steps: np.ndarray
    step_seconds: np.ndarray
    active: np.ndarray
    final: models.Ensemble | None = None
    copies: list | None = None
    resets: np.ndarray | None = None      # (n_copies,) guard resets per copy
    iterations: np.ndarray | None = None  # (n_copies,) Adam iterations spent per copy
    losses: dict | None = None            # (r, j): (n_steps_j, iters) training loss of each iteration (when recorded)


def run(pretrained: models.Ensemble, trajectories, seeds, cfg: OnlineConfig = OnlineConfig(),
        record_before: bool = False, keep_final: bool = False, progress: bool = True,
        backend: str = "auto", traj_keys=None, threads: int | None = None,
        partial: bool = False, record_losses: bool = False) -> OnlineResult:
    """RLSTM on every (repeat r, trajectory j) pair in lockstep.

    ``pretrained``: LSTM ensemble with one copy per repeat; ``trajectories``:
    list of :class:`~rlstm_utils.data.normalise.TrajectoryWindows` (or of (n_j, 3)
    normalised arrays); ``seeds[r]`` seeds repeat r. Predictions are in each
    window's normalised units (undo with ``mu``/``sigma`` of window t - window);
    ``traj_keys[j]`` (default j) names trajectory j in the random streams;
    ``backend``: see :func:`rlstm_utils.learning.training.resolve_backend`. ``partial``: also predict
    at the last steps whose later targets lie past the end (t up to n - 1; training at t
    only ever uses points 1..t), as :func:`rlstm_utils.data.windows.make_windows` does with ``partial``.

    Fewer iterations (``cfg``, both off by default): ``skip_radius > 0`` skips a copy's retraining at t
    when its prediction of point t (made at t - 1) lies within that distance of the point (Euclidean,
    normalised units of that window); ``stop_patience > 0`` runs the k iterations in chunks of that many
    and stops a copy once a chunk's mean loss is not ``stop_tol`` below its best chunk's. Each copy keeps
    its own Adam step count then, so it trains as it would alone. ``iterations`` counts what was spent.
    ``record_losses``: keep the loss (eq. 12) of every training iteration, before its update, in ``losses``
    (NaN for iterations a copy did not run); the numbers are the same with or without it.
    """
    backend = resolve_backend(backend)
    R, J = pretrained.n_copies, len(trajectories)
    span = first_step(cfg.window, cfg.horizon)
    wins = [as_windows(t, cfg.window, cfg.horizon) for t in trajectories]
    lengths = np.array([w.n_points for w in wins])
    last_t = lengths - (1 if partial else cfg.horizon)              # last step with known target(s)
    copies = [(r, j) for r in range(R) for j in range(J) if last_t[j] >= span]
    rep = torch.tensor([r for r, _ in copies])
    traj = torch.tensor([j for _, j in copies])
    if not copies:                            # no trajectory long enough: nothing to run
        return OnlineResult({}, {}, np.array([], int), np.array([]), np.array([], int), None, [],
                            np.zeros(0, np.int64), np.zeros(0, np.int64))
    all_windows = np.ascontiguousarray(np.concatenate([w.Z for w in wins]), np.float32)
    woff = np.concatenate([[0], np.cumsum([len(w.Z) for w in wins])[:-1]]).astype(np.int64)
    # window k of trajectory j: rows (woff[j] + k) * span
    flat_data = all_windows.reshape(-1, all_windows.shape[-1])
    windows_t = torch.as_tensor(all_windows)
    keys = list(range(J)) if traj_keys is None else [int(k) for k in traj_keys]
    rngs = [np.random.default_rng([int(seeds[r]), keys[j]]) for r, j in copies]

    init = pretrained.select(rep)
    model = init.select(torch.arange(len(copies)))
    opt = fast.FlatAdam(model.flat, cfg.lr)
    final = init.flat.detach().clone() if keep_final else None     # each copy's weights when it ends
    alive = np.arange(len(copies))            # positions in `copies` of the current members
    preds = {c: [] for c in copies}
    before = {c: [] for c in copies}
    steps = np.arange(span, last_t.max() + 1) if copies else np.array([], int)
    secs, active = [], []
    resets = np.zeros(len(copies), np.int64)          # guard resets per copy (cfg.clip > 0)
    spent = np.zeros(len(copies), np.int64)           # Adam iterations per copy
    adaptive = cfg.stop_patience > 0 or cfg.skip_radius > 0
    copy_steps = np.zeros(len(copies), np.int64)      # Adam steps per copy (adaptive: they differ)
    step_fn = fast.loss_and_grad if backend == "torch" else fast.autograd_loss_and_grad
    loss_log = {c: [] for c in copies} if record_losses else None
    for t in tqdm(steps, desc="RLSTM online", disable=not progress, mininterval=10.0, file=sys.stdout):
        done = last_t[traj[alive].numpy()] < t
        if done.any():                         # trajectories that ended leave the ensemble
            if keep_final:
                final[torch.as_tensor(alive[done])] = model.flat.detach()[torch.as_tensor(np.flatnonzero(done))]
            keep = np.flatnonzero(~done)
            model = model.select(keep)
            opt = opt.select(model.flat, keep)
            alive = alive[keep]
        tj = traj[alive]
        wid = woff[tj.numpy()]                                      # first window of each copy's trajectory
        last = windows_t[torch.as_tensor(wid + t - cfg.window)][:, None, :cfg.window]   # points t-14..t
        tic = time.perf_counter()
        if record_before:
            y0 = models.predict(model, last)[:, 0]
        if not cfg.carry:
            model = init.select(torch.as_tensor(alive))
            opt = fast.FlatAdam(model.flat, cfg.lr)
        n_windows = t - span + 1
        u = np.stack([rngs[c].random(cfg.iters) for c in alive], 1)  # (iters, E)
        starts = np.floor(u * n_windows).astype(np.int64)
        step_losses = np.full((cfg.iters, len(alive)), np.nan, np.float32)
        if adaptive:
            if not cfg.carry:
                copy_steps[alive] = 0
            train = np.ones(len(alive), bool)
            if cfg.skip_radius > 0 and t > span:          # the point t against its prediction from t - 1
                seen = windows_t[torch.as_tensor(wid + t - 1 - cfg.window), cfg.window].numpy()
                prev = np.stack([preds[copies[c]][-1][0] for c in alive])
                train = np.linalg.norm(prev - seen, axis=1) > cfg.skip_radius
            spent[alive] += _adaptive_step(model, opt, copy_steps, alive, train, flat_data, windows_t, starts,
                                           wid, span, cfg, backend, threads, step_fn, resets,
                                           init.flat[torch.as_tensor(alive)], step_losses)
        elif backend == "native" and cfg.clip <= 0:          # the paper's loop, unguarded
            step_losses = native.train(model, opt, flat_data, (starts + wid) * span, threads)
        elif backend == "native":
            bad = np.zeros(len(alive), np.int32)
            losses = step_losses = native.train(model, opt, flat_data, (starts + wid) * span, threads, cfg.clip, bad)
            resets[alive] += _reset_broken(model, opt, init.flat[torch.as_tensor(alive)], bad > 0, losses)
        else:
            ids = torch.as_tensor(starts + wid)
            bad_t, worst = torch.zeros(len(alive), dtype=torch.bool), torch.zeros(len(alive))
            for i in range(cfg.iters):
                win = windows_t[ids[i]].unsqueeze(1)
                loss = step_fn(model, win[:, :, :cfg.window], win[:, :, cfg.window:])
                step_losses[i] = loss.numpy()
                if cfg.clip > 0:
                    fast.guarded_step(opt, loss, cfg.clip, bad_t)
                    worst = torch.maximum(worst, torch.nan_to_num(loss, nan=0.0))
                else:
                    opt.step()
            if cfg.clip > 0:
                resets[alive] += _reset_broken(model, opt, init.flat[torch.as_tensor(alive)], bad_t.numpy(),
                                               worst.numpy()[None])
        if not adaptive:
            spent[alive] += cfg.iters
        y = models.predict(model, last)[:, 0]
        secs.append(time.perf_counter() - tic)
        active.append(len(alive))
        for k, c in enumerate(alive):
            preds[copies[c]].append(y[k])
            if record_losses:
                loss_log[copies[c]].append(step_losses[:, k])
            if record_before:
                before[copies[c]].append(y0[k])
    out_final = None
    if keep_final and copies:
        final[torch.as_tensor(alive)] = model.flat.detach()
        out_final = init.select(torch.arange(len(copies)))
        with torch.no_grad():
            out_final.flat.copy_(final)
    stack = lambda d: {c: np.array(v) for c, v in d.items()}  # noqa: E731
    return OnlineResult(stack(preds), stack(before) if record_before else {}, steps,
                        np.array(secs), np.array(active), out_final, copies, resets, spent,
                        stack(loss_log) if record_losses else None)


def _adaptive_step(model, opt, copy_steps, alive, train, flat_data, windows_t, starts, wid, span, cfg, backend,
                   threads, step_fn, resets, init_flat, record=None) -> np.ndarray:
    """One online step with early stopping: chunks of ``cfg.stop_patience`` iterations (all k at once when
    off) for the copies in ``train``, grouped by Adam step count so that each trains as it would alone.
    Guards as in the fixed-k loop. Returns the iterations spent per member of ``alive``; ``record``
    (iters, E), when given, receives the losses of the iterations run."""
    E = len(alive)
    chunk = cfg.stop_patience if cfg.stop_patience > 0 else cfg.iters
    best = np.full(E, np.inf)
    spent, worst = np.zeros(E, np.int64), np.zeros((1, E), np.float32)
    bad = np.zeros(E, bool)
    for s0 in range(0, cfg.iters, chunk):
        idx_all = np.flatnonzero(train)
        if not len(idx_all):
            break
        n = min(chunk, cfg.iters - s0)
        losses = np.zeros((n, E), np.float32)
        for steps in np.unique(copy_steps[alive[idx_all]]):
            idx = idx_all[copy_steps[alive[idx_all]] == steps]
            sub = model.select(idx)
            sub_opt = opt.select(sub.flat, idx)
            sub_opt.steps = int(steps)
            st = starts[s0:s0 + n, idx] + wid[idx]
            if backend == "native":
                flags = np.zeros(len(idx), np.int32)
                losses[:, idx] = native.train(sub, sub_opt, flat_data, st * span, threads, cfg.clip, flags)
                bad[idx] |= flags > 0
            else:
                ids, bad_t = torch.as_tensor(st), torch.zeros(len(idx), dtype=torch.bool)
                for i in range(n):
                    win = windows_t[ids[i]].unsqueeze(1)
                    loss = step_fn(sub, win[:, :, :cfg.window], win[:, :, cfg.window:])
                    losses[i, idx] = loss.numpy()
                    fast.guarded_step(sub_opt, loss, cfg.clip, bad_t) if cfg.clip > 0 else sub_opt.step()
                bad[idx] |= bad_t.numpy()
            with torch.no_grad():
                ti = torch.as_tensor(idx)
                model.flat[ti] = sub.flat.detach()
                opt.m[ti], opt.v[ti] = sub_opt.m, sub_opt.v
        copy_steps[alive[idx_all]] += n
        if record is not None:
            record[s0:s0 + n, idx_all] = losses[:, idx_all]
        spent[idx_all] += n
        worst[0, idx_all] = np.maximum(worst[0, idx_all], np.nan_to_num(losses[:, idx_all], nan=0.0).max(0))
        if cfg.stop_patience > 0:
            mean = losses[:, idx_all].mean(0)
            improved = mean < best[idx_all] * (1 - cfg.stop_tol)
            best[idx_all] = np.where(improved, mean, best[idx_all])
            train[idx_all[~improved]] = False
    if cfg.clip > 0:
        resets[alive] += _reset_broken(model, opt, init_flat, bad, worst)
    return spent


def _reset_broken(model, opt, init_flat, bad, losses) -> np.ndarray:
    """Reset every copy flagged ``bad``, with a non-finite weight, or whose loss exploded,
    to ``init_flat`` (its pretrained weights) with fresh Adam state; 1 per reset copy."""
    with torch.no_grad():
        finite = torch.isfinite(model.flat).all(1).numpy()
    broken = np.asarray(bad, bool) | ~finite | (np.nan_to_num(losses, nan=np.inf).max(0) > fast.LOSS_LIMIT)
    if broken.any():
        fast.reset_copies(model.flat.data, opt, init_flat, np.flatnonzero(broken))
    return broken.astype(np.int64)
