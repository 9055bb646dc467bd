"""Online RLSTM throughput: the naive loop against the lockstep trainer, in one run.

The workload is RLSTM's: one Adam iteration = one random window (15 points in,
2 out) per model copy, LSTM hidden 16, batch of one per copy. Reported:
model-iterations per second, the ratio to the naive reference measured in
this same run, and how many UAVs that follows in real time
(throughput / (300 iterations / 2 s broadcast interval)).

    python benchmarks/online_throughput.py [--seconds 3] [--threads 2]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from rlstm_utils import fast, models, native

ITERS_PER_POINT, INTERVAL_S = 300, 2.0


def windows(rng, n_rows=20_000):
    t = np.arange(n_rows) * 0.05
    return np.stack([np.sin(t), np.cos(0.7 * t), 0.1 * np.sin(0.3 * t)], 1).astype(np.float32) + \
        rng.normal(0, 0.01, (n_rows, 3)).astype(np.float32)


def naive(data, rng, seconds):
    """A batch-of-one torch.nn.LSTM + Linear loop with torch.optim.Adam."""
    lstm, head = torch.nn.LSTM(3, 16, batch_first=True), torch.nn.Linear(16, 6)
    opt = torch.optim.Adam([*lstm.parameters(), *head.parameters()], lr=0.01)
    X = torch.as_tensor(data)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        s = int(rng.integers(0, len(data) - 17))
        x, y = X[s:s + 15].unsqueeze(0), X[s + 15:s + 17].reshape(1, 6)
        out, _ = lstm(x)
        loss = ((head(out[:, -1]) - y) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        n += 1
    return n / (time.perf_counter() - t0)


def lockstep(data, rng, E, seconds, backend, threads):
    """E copies, each on its own window, ITERS_PER_POINT iterations per call (one RLSTM step)."""
    model = models.build("lstm", E, seeds=range(E))
    opt = fast.FlatAdam(model.flat, lr=0.01)
    X = torch.as_tensor(data)
    span = torch.arange(17)
    iters = ITERS_PER_POINT if backend == "native" else 20
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds or n == 0:
        starts = rng.integers(0, len(data) - 17, (iters, E))
        if backend == "native":
            native.train(model, opt, data, starts, threads=threads)
        else:
            for i in range(iters):
                win = X[torch.as_tensor(starts[i])[:, None] + span].unsqueeze(1)
                fast.loss_and_grad(model, win[:, :, :15], win[:, :, 15:])
                opt.step()
        n += iters * E
    return n / (time.perf_counter() - t0)


def agreement(data, rng, n_steps=50):
    """Largest loss difference between the native path and autograd on the reference cell."""
    E = 4
    a, b = models.build("lstm", E, seeds=range(E)), models.build("lstm", E, seeds=range(E))
    oa, ob = fast.FlatAdam(a.flat), fast.FlatAdam(b.flat)
    starts = rng.integers(0, len(data) - 17, (n_steps, E))
    la = native.train(a, oa, data, starts) if native.available() else None
    X, span, lb = torch.as_tensor(data), torch.arange(17), []
    for i in range(n_steps):
        win = X[torch.as_tensor(starts[i])[:, None] + span].unsqueeze(1)
        lb.append(fast.autograd_loss_and_grad(b, win[:, :, :15], win[:, :, 15:]).numpy())
        ob.step()
    if la is None:
        return float("nan")
    return float(np.abs(la - np.array(lb)).max())


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=3.0, help="measuring time per row")
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--copies", type=int, nargs="+", default=[1, 10, 100, 1000])
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    data = windows(rng)
    if native.available():
        lockstep(data, rng, 10, 0.2, "native", args.threads)      # build and warm up
    diff = agreement(data, rng)
    print(f"threads: {args.threads}; native kernels: {'yes' if native.available() else 'no'}")
    print(f"agreement, 50 Adam steps x 4 copies: max |loss(native) - loss(autograd reference)| = {diff:.2e}")
    ref = naive(data, rng, args.seconds)
    rows = [("naive torch.nn.LSTM + Adam, batch of one", 1, ref)]
    for E in args.copies:
        rows.append(("lockstep, PyTorch fast path", E, lockstep(data, rng, E, args.seconds, "torch", args.threads)))
    if native.available():
        for E in args.copies:
            rows.append(("lockstep, native kernels", E, lockstep(data, rng, E, args.seconds, "native", args.threads)))
    print(f"\n| {'trainer':42s} | {'copies E':>8s} | {'model-iterations/s':>18s} | {'x naive':>8s} | "
          f"{'UAVs in real time':>17s} |")
    print(f"|{'-' * 44}|{'-' * 10}|{'-' * 20}|{'-' * 10}|{'-' * 19}|")
    for name, E, r in rows:
        print(f"| {name:42s} | {E:8d} | {r:18,.0f} | {r / ref:8.1f} | "
              f"{r / (ITERS_PER_POINT / INTERVAL_S):17,.0f} |")
    if native.available() and 1000 in args.copies:
        best = rows[-1][2] if rows[-1][1] == 1000 else max(r for _, E, r in rows if E == 1000)
        print(f"\nE = 1000: {best:,.0f} model-iterations/s, {best / ref:.0f}x the naive reference "
              f"({'meets' if best >= 150_000 and best / ref >= 100 else 'below'} the 150,000/s and 100x target)")


if __name__ == "__main__":
    main()
