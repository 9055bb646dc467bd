"""Online RLSTM throughput: the naive loop against the lockstep trainer, in one run.

The workload is RLSTM's: one Adam iteration = one random window (15 points in,
2 out) per model copy, LSTM hidden 16, batch of one per copy. Reported:
model-iterations per second, the ratio to the naive reference measured in
this same run, and how many UAVs that follows in real time
(throughput / (300 iterations / 2 s broadcast interval)), and a roofline line:
the achieved GFLOP/s of each trainer (model-iterations/s x the FLOPs of one
model-iteration, counted from the shapes by :func:`flops_per_iteration`) against
the machine's single-precision peak measured in the same run (a large
``torch.mm``, :func:`measured_peak`). The native rows are run for each build
(``portable``, the default, and ``fast``, opt-in) with ``--builds``.

    python benchmarks/online_throughput.py [--seconds 3] [--threads 2] [--builds portable fast] [--repeat 1]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from rlstm_utils.learning import fast, models, native

ITERS_PER_POINT, INTERVAL_S = 300, 2.0


def flops_per_iteration(I=3, H=16, W=15, HZ=2) -> dict:
    """FLOPs of one model-iteration (one window, batch of one) of the LSTM + linear head + Adam.

    Convention: a multiply-add is 2 FLOPs; every other +, -, *, / and sqrt is 1; exp and tanh count
    1 each (so a sigmoid 1/(1 + exp(-x)) is 3). Per time step of the forward pass: the gate
    pre-activations 2 * 4H I (biases folded in) and, from the second step on, 2 * 4H H (the first step's
    h_{-1} is 0), 3H sigmoids and H tanh, c = f c' + i g (3H), tanh(c) and h = o tanh(c) (2H).
    Head: y = W h + b (2 O H), loss and its derivative (5 O). Per time step of the backward pass: the
    gate derivatives (22 H: the chain rule through h = o tanh(c), c = f c' + i g and the
    nonlinearities), the bias gradient (4H), the input-weight gradient 2 * 4H I, and from the second step
    on the recurrent weights gradient plus dh_{t-1} 2 * 2 * 4H H; head backward 2 O H (dW) + O (db) +
    2 O H (dh). Adam: 13 per parameter (m: 3, v: 4, the update: 6). Only the products the kernels
    compute are counted: the first step's recurrent products (by zeros) are not.
    """
    G, O = 4 * H, HZ * I
    P = G * I + G * H + 2 * G + O * H + O
    fwd = W * (2 * G * I + 3 * 3 * H + H + 3 * H + 2 * H) + (W - 1) * 2 * G * H
    head = 2 * O * H + 5 * O + 2 * O * H + O + 2 * O * H
    bwd = W * (22 * H + G + 2 * G * I) + (W - 1) * 4 * G * H + 2 * G + G * I
    adam = 13 * P
    return dict(forward=fwd, head=head, backward=bwd, adam=adam, total=fwd + head + bwd + adam, params=P)


def measured_peak(threads, n=2048, seconds=1.0):
    """Single-precision GFLOP/s of a large matrix product (torch.mm, n x n), the best of a few runs."""
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)
    best, t_end = 0.0, time.perf_counter() + seconds
    while time.perf_counter() < t_end or best == 0.0:
        t0 = time.perf_counter()
        torch.mm(a, b)
        best = max(best, 2 * n ** 3 / (time.perf_counter() - t0) / 1e9)
    return best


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


def lockstep(data, rng, E, seconds, backend, threads, build=None):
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
            native.train(model, opt, data, starts, threads=threads, build=build)
        else:
            for i in range(iters):
                win = X[torch.as_tensor(starts[i])[:, None] + span].unsqueeze(1)
                fast.loss_and_grad(model, win[:, :, :15], win[:, :, 15:])
                opt.step()
        n += iters * E
    return n / (time.perf_counter() - t0)


def agreement(data, rng, n_steps=50, build=None):
    """Largest loss difference between the native path and autograd on the reference cell."""
    E = 4
    a, b = models.build("lstm", E, seeds=range(E)), models.build("lstm", E, seeds=range(E))
    oa, ob = fast.FlatAdam(a.flat), fast.FlatAdam(b.flat)
    starts = rng.integers(0, len(data) - 17, (n_steps, E))
    la = native.train(a, oa, data, starts, build=build) if native.available() else None
    X, span, lb = torch.as_tensor(data), torch.arange(17), []
    for i in range(n_steps):
        win = X[torch.as_tensor(starts[i])[:, None] + span].unsqueeze(1)
        lb.append(fast.autograd_loss_and_grad(b, win[:, :, :15], win[:, :, 15:]).numpy())
        ob.step()
    if la is None:
        return float("nan")
    return float(np.abs(la - np.array(lb)).max())


def measure(args, data, rng, builds):
    """One run: the peak before and after, the naive reference and every row (name, E, iterations/s)."""
    peak_before = measured_peak(args.threads)
    ref = naive(data, rng, args.seconds)
    rows = [("naive torch.nn.LSTM + Adam, batch of one", 1, ref)]
    for E in args.copies:
        rows.append(("lockstep, PyTorch fast path", E, lockstep(data, rng, E, args.seconds, "torch", args.threads)))
    for build in builds:
        for E in args.copies:
            rows.append((f"lockstep, native kernels ({build})", E,
                         lockstep(data, rng, E, args.seconds, "native", args.threads, build)))
    return peak_before, measured_peak(args.threads), ref, rows


def report(args, flops, builds, peak_before, peak_after, ref, rows):
    """The table and the roofline lines of one run."""
    peak = max(peak_before, peak_after)            # the machine's limit: the better of the two measurements
    print(f"\n| {'trainer':42s} | {'copies E':>8s} | {'model-iterations/s':>18s} | {'x naive':>8s} | "
          f"{'UAVs in real time':>17s} | {'GFLOP/s':>8s} | {'% of peak':>9s} |")
    print(f"|{'-' * 44}|{'-' * 10}|{'-' * 20}|{'-' * 10}|{'-' * 19}|{'-' * 10}|{'-' * 11}|")
    for name, E, r in rows:
        gf = r * flops["total"] / 1e9
        print(f"| {name:42s} | {E:8d} | {r:18,.0f} | {r / ref:8.1f} | "
              f"{r / (ITERS_PER_POINT / INTERVAL_S):17,.0f} | {gf:8.2f} | {100 * gf / peak:8.1f}% |")
    print(f"\nroofline: one model-iteration = {flops['total'] / 1e3:.1f} kFLOP (forward {flops['forward']:,}, "
          f"head {flops['head']:,}, backward {flops['backward']:,}, Adam {flops['adam']:,} on "
          f"{flops['params']:,} parameters); measured single-precision peak, torch.mm 2048 x 2048 on "
          f"{args.threads} threads: {peak_before:.1f} GFLOP/s before the rows, {peak_after:.1f} after; "
          f"% of peak uses {peak:.1f}")
    for build in builds:
        best = headline(rows, build, max(args.copies))
        gf = best * flops["total"] / 1e9
        print(f"roofline ({build}): best native row {gf:.1f} GFLOP/s = {100 * gf / peak:.1f}% of the measured "
              f"peak, {best / ref:.0f}x the naive reference"
              + (f" ({'meets' if meets(best, ref) else 'below'} the 600,000/s and 500x "
                 "throughput target)" if max(args.copies) == 1000 else ""))


def headline(rows, build, E):
    """The native row of ``build`` at E copies (0 when not measured)."""
    return max((r for name, e, r in rows if e == E and f"({build})" in name), default=0.0)


def meets(rate, ref):
    """The throughput target: 600,000 model-iterations/s and 500x the naive loop of the same run."""
    return rate >= 600_000 and rate / ref >= 500


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=3.0, help="measuring time per row")
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--copies", type=int, nargs="+", default=[1, 10, 100, 1000])
    p.add_argument("--builds", nargs="+", default=list(native.BUILDS), choices=native.BUILDS,
                   help="native builds to measure (default: both)")
    p.add_argument("--repeat", type=int, default=1,
                   help="whole runs, one after another, then the spread of the native rows at the largest E "
                        "(a shared machine's speed moves from minute to minute)")
    args = p.parse_args()
    if args.repeat < 1:
        p.error("--repeat must be at least 1")
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    data = windows(rng)
    builds = args.builds if native.available() else []
    for build in builds:
        lockstep(data, rng, 10, 0.2, "native", args.threads, build)      # build and warm up
    print(f"threads: {args.threads}; native kernels: {', '.join(builds) or 'no'}")
    for build in builds:
        diff = agreement(data, rng, build=build)
        print(f"agreement ({build}), 50 Adam steps x 4 copies: "
              f"max |loss(native) - loss(autograd reference)| = {diff:.2e}")
    flops = flops_per_iteration()
    runs = []
    for i in range(args.repeat):
        if args.repeat > 1:
            print(f"\nrun {i + 1} of {args.repeat}")
        runs.append(measure(args, data, rng, builds))
        report(args, flops, builds, *runs[-1])
    if args.repeat > 1:
        E = max(args.copies)
        for build in builds:
            rates = np.array([headline(rows, build, E) for _, _, _, rows in runs])
            refs = np.array([ref for _, _, ref, _ in runs])
            ratios = rates / refs
            print(f"\nover {args.repeat} runs, native kernels ({build}) at E = {E}: model-iterations/s "
                  f"min {rates.min():,.0f}, median {np.median(rates):,.0f}, max {rates.max():,.0f}; x naive "
                  f"min {ratios.min():.0f}, median {np.median(ratios):.0f}, max {ratios.max():.0f}"
                  + (f"; {sum(meets(h, r) for h, r in zip(rates, refs))} of {args.repeat} runs meet "
                     "the throughput target" if E == 1000 else ""))


if __name__ == "__main__":
    main()
