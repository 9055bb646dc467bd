"""The native kernels, compiled on first use: the training loop (``_kernels.c``), the IMM filter
(``_imm.c``, a motion model of :mod:`rlstm_utils.predictors.imm`) and the probability probe's far-pair test
(``_pairs.c``, :mod:`rlstm_utils.surveillance.probability`).

The C files are compiled with the system C compiler (``$CC``, default ``cc``)
into one shared library cached under ``~/.cache/rlstm_utils/`` by a hash of the
sources, the flags and the CPU; loading it takes milliseconds afterwards. Two
builds: ``portable``, the default, gives the same bits on any x86-64 machine and
thread count; ``fast`` (opt-in, ``RLSTM_BUILD=fast``) is the machine's fastest. If
no compiler is available the project still works: :func:`available` returns
False and training falls back to the PyTorch fast path (``fast.py``), which
computes the same thing more slowly. ``RLSTM_NATIVE=0`` disables it.
"""
from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import subprocess
from functools import cache
from pathlib import Path

import numpy as np

from ..core import paths

log = logging.getLogger(__name__)

SOURCES = tuple(Path(__file__).with_name(f) for f in ("_kernels.c", "_imm.c", "_pairs.c"))
COMMON = ["-O3", "-fopenmp", "-fPIC", "-shared", "-std=c99"]
# portable (the default): IEEE arithmetic in source order, fused multiply-adds only where the kernel writes
# them (fmaf / vfma: rounded once, so the same value with or without FMA hardware), exp/tanh written in the
# kernel, so a run gives the same bits on any x86-64 machine and any thread count (tests/test_portable.py);
# AVX2 / AVX-512 / FMA (when the CPU has them) only change how many lanes one instruction fills and whether
# a fused multiply-add is one instruction (checked: SSE2, AVX2 and AVX2 + FMA builds give the same bits;
# without FMA hardware each fmaf is a libm call, about 25x slower). -fno-math-errno / -fno-trapping-math
# change no value.
PORTABLE = ["-ffp-contract=off", "-fno-fast-math", "-fno-math-errno", "-fno-trapping-math"]
# fast (opt-in, RLSTM_BUILD=fast): the machine's widest vectors, reassociated sums and libm's approximations:
# faster, but the last bits depend on the CPU and the compiler
FAST = ["-march=native", "-mprefer-vector-width=512", "-ffast-math", "-DRLSTM_FAST"]
BUILDS = ("portable", "fast")
ARCH_CODES = {"mlp": 0, "rnn": 1, "lstm": 2, "bilstm": 3}


def _cpu_id() -> str:
    try:
        info = Path("/proc/cpuinfo").read_text()
        return next((ln for ln in info.splitlines() if ln.startswith("flags")), platform.processor())
    except OSError:
        return platform.processor()


def build_mode(build: str | None = None) -> str:
    """``build``, else ``RLSTM_BUILD`` (``portable``, the default, or ``fast``)."""
    build = build or os.environ.get("RLSTM_BUILD") or "portable"
    if build not in BUILDS:
        raise ValueError(f"RLSTM_BUILD={build!r}: choose from {', '.join(BUILDS)}")
    return build


def flags(build: str | None = None) -> list[str]:
    """The compiler flags of a build."""
    if build_mode(build) == "fast":
        return COMMON + FAST
    cpu = _cpu_id().split() if platform.machine().lower() in ("x86_64", "amd64") else []
    if all(f in cpu for f in ("avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl")):
        return COMMON + PORTABLE + ["-march=x86-64-v4", "-mprefer-vector-width=512"]   # 16 copies per block
    return COMMON + PORTABLE + (["-mavx2"] if "avx2" in cpu else []) + (["-mfma"] if "fma" in cpu else [])


def library(build: str | None = None):
    """The loaded library of ``build`` (see :func:`build_mode`), or None when it cannot be built."""
    if os.environ.get("RLSTM_NATIVE", "1") == "0":
        return None
    return _library(build_mode(build))


SYMBOLS = ("rlstm_train", "rlstm_grad", "rlstm_imm_filter", "rlstm_pairs_near")


def built_path(build: str) -> Path:
    """Where the compiled library of ``build`` is cached: keyed by the source, the compiler, its flags and
    the CPU, so a changed kernel or machine never loads a stale build."""
    cc = os.environ.get("CC", "cc")
    code = b"".join(f.read_bytes() for f in SOURCES)
    key = hashlib.sha256(code + " ".join([cc] + flags(build)).encode() + _cpu_id().encode())
    return paths.cache_dir() / f"kernels-{build}-{key.hexdigest()[:16]}.so"


def _load(path: Path):
    """The library at ``path`` with every kernel it must have; OSError if it cannot be loaded."""
    lib = ctypes.CDLL(str(path))
    missing = [name for name in SYMBOLS if not hasattr(lib, name)]
    if missing:
        raise OSError(f"{path} lacks {', '.join(missing)}")
    return lib


def _compile(cc: str, opts: list, tmp: Path) -> None:
    subprocess.run([cc, *opts, *map(str, SOURCES), "-o", str(tmp), "-lm"], check=True, capture_output=True, text=True)
    _load(tmp)                      # a compiler that wrote a broken file: refused before it is cached


@cache
def _library(build: str):
    cc = os.environ.get("CC", "cc")
    opts = flags(build)
    target = built_path(build)
    cpu = _cpu_id().split()
    if build == "portable" and cpu[:1] == ["flags"] and "fma" not in cpu:
        log.warning("this CPU has no FMA instructions: the portable kernels compute each fused multiply-add "
                    "in software (the same results, many times slower); RLSTM_BUILD=fast avoids that")
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            paths.write_atomic(target, lambda tmp: _compile(cc, opts, tmp))
        except (OSError, subprocess.CalledProcessError) as exc:
            log.warning("native kernels unavailable (%s); using the PyTorch fast path",
                        (getattr(exc, "stderr", "") or "").strip() or exc)
            return None
    # idle OpenMP threads sleep instead of spinning: two notebooks may share the cores
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    try:
        lib = _load(target)
    except OSError as exc:          # a cached build that is broken (cut short, another machine's): never reused
        log.warning("the cached native kernels cannot be loaded (%s): removed %s; using the PyTorch fast path",
                    exc, target)
        target.unlink(missing_ok=True)
        return None
    f, i, i64, fl = ctypes.POINTER(ctypes.c_float), ctypes.c_int, ctypes.POINTER(ctypes.c_int64), ctypes.c_float
    lib.rlstm_train.argtypes = [i, i, i, f, f, f, ctypes.c_long, f, i64, i, i, i, i, i, fl, fl, fl, fl, f, i, fl,
                                ctypes.POINTER(i)]
    lib.rlstm_train.restype = i
    lib.rlstm_grad.argtypes = [i, i, i, f, f, f, i64, i, i, i, i, f]
    lib.rlstm_grad.restype = i
    d = ctypes.POINTER(ctypes.c_double)
    dbl = ctypes.c_double
    lib.rlstm_imm_filter.argtypes = [i, i, i, d, d, d, d, dbl, dbl, dbl, d, d, d, i]
    lib.rlstm_imm_filter.restype = i
    lib.rlstm_pairs_near.argtypes = [ctypes.c_long, i, d, d, d, i64, d, dbl, dbl, dbl, dbl,
                                     ctypes.POINTER(ctypes.c_ubyte)]
    lib.rlstm_pairs_near.restype = None
    return lib


def default_threads(threads: int | None = None) -> int:
    """``threads``, else ``RLSTM_THREADS`` (the report sets it for datasets run side by side, so two
    processes do not oversubscribe the cores), else every core."""
    return max(1, int(threads or os.environ.get("RLSTM_THREADS") or os.cpu_count() or 1))


def available() -> bool:
    return library() is not None


def _ptr(a: np.ndarray, kind=ctypes.c_float):
    assert a.flags.c_contiguous, "arrays passed to the kernels must be C-contiguous"
    return a.ctypes.data_as(ctypes.POINTER(kind))


def train(model, opt, data: np.ndarray, starts: np.ndarray, threads: int | None = None,
          clip: float = 0.0, bad: np.ndarray | None = None, build: str | None = None) -> np.ndarray:
    """Run ``len(starts)`` Adam iterations on every copy, in place.

    ``model``: an Ensemble; ``opt``: its :class:`fast.FlatAdam` (state is
    updated); ``data`` (N, 3) float32 rows; ``starts`` (n_steps, E) int64 row
    index of each window's first point; ``threads`` defaults to every core.
    Returns the losses (n_steps, E). ``clip > 0`` turns the guards on: each copy's
    gradient is clipped to that norm, and a copy whose loss or gradient is not finite
    stops updating and is flagged in ``bad`` (E,) int32, which the caller resets.
    ``build``: which compiled kernels (default :func:`build_mode`).
    """
    lib = library(build)
    params = model.flat.detach().numpy()
    m, v = opt.m.numpy(), opt.v.numpy()
    data = np.ascontiguousarray(data, np.float32)
    starts = np.ascontiguousarray(starts, np.int64)
    n_steps, E = starts.shape
    if E != model.n_copies:
        raise ValueError(f"starts has {E} columns for {model.n_copies} copies")
    if starts.size and (starts.min() < 0 or starts.max() + model.window + model.horizon > len(data)):
        raise IndexError("a window runs past the end of the data")
    losses = np.empty((n_steps, E), np.float32)
    flags = bad if bad is not None else np.zeros(E, np.int32)
    if flags.dtype != np.int32 or not flags.flags.c_contiguous or len(flags) != E:
        raise ValueError("bad must be a contiguous int32 array with one entry per copy")
    rc = lib.rlstm_train(ARCH_CODES[model.arch], E, params.shape[1], _ptr(params), _ptr(m), _ptr(v),
                         opt.steps, _ptr(data), _ptr(starts, ctypes.c_int64), n_steps, model.n_features,
                         model.hidden, model.window, model.horizon, opt.lr, opt.betas[0], opt.betas[1],
                         opt.eps, _ptr(losses), default_threads(threads),
                         float(clip), _ptr(flags, ctypes.c_int))
    if rc:
        raise MemoryError("native kernels could not allocate their buffers")
    opt.steps += n_steps
    return losses


def grad(model, data: np.ndarray, starts: np.ndarray, build: str | None = None):
    """Loss and gradient of one window per copy (for the agreement tests)."""
    lib = library(build)
    params = np.ascontiguousarray(model.flat.detach().numpy())
    grads = np.zeros_like(params)
    losses = np.empty(model.n_copies, np.float32)
    data = np.ascontiguousarray(data, np.float32)
    starts = np.ascontiguousarray(starts, np.int64)
    lib.rlstm_grad(ARCH_CODES[model.arch], model.n_copies, params.shape[1], _ptr(params), _ptr(grads),
                   _ptr(data), _ptr(starts, ctypes.c_int64), model.n_features, model.hidden, model.window,
                   model.horizon, _ptr(losses))
    return losses, grads


SMALL_BATCH = 256          # windows per thread at least: a live batch of a few dozen tracks runs on one thread


def imm_filter(z: np.ndarray, tau: np.ndarray, rates: np.ndarray, trans: np.ndarray, q: float, r: float,
               v0_std: float, threads: int | None = None):
    """:func:`rlstm_utils.predictors.imm.imm_filter` in the kernels (float64): ``(x, P, mu)`` of every window, or
    None when the kernels are unavailable. Each window is filtered on its own, so the thread count (at most one per
    :data:`SMALL_BATCH` windows) changes only the time."""
    lib = library()
    if lib is None:
        return None
    z = np.ascontiguousarray(z, np.float64)
    tau = np.ascontiguousarray(tau, np.float64)
    rates = np.ascontiguousarray(rates, np.float64)
    trans = np.ascontiguousarray(trans, np.float64)
    M, W, J = z.shape[0], z.shape[1], len(rates)
    x, P, mu = np.empty((M, J, 4)), np.empty((M, J, 4, 4)), np.empty((M, J))
    d = ctypes.c_double
    rc = lib.rlstm_imm_filter(M, W, J, _ptr(z, d), _ptr(tau, d), _ptr(rates, d), _ptr(trans, d), float(q),
                              float(r), float(v0_std), _ptr(x, d), _ptr(P, d), _ptr(mu, d),
                              min(default_threads(threads), max(1, M // SMALL_BATCH)))
    if rc:
        raise ValueError(f"the native IMM takes 1 to 8 modes, not {J}")
    return x, P, mu


def pairs_near(pos: np.ndarray, sig_h: np.ndarray, sig_v: np.ndarray, pairs: np.ndarray, rho: np.ndarray | None,
               min_h: float, min_v: float, z: float, div: float) -> np.ndarray | None:
    """The far-pair test of :func:`rlstm_utils.surveillance.probability.probe` in the kernels: a boolean (P,), True
    for the pairs it must compute (``div``: the plane's stretch with its margin, 0 for none), or None when the
    kernels are unavailable. The same pairs as the NumPy test, to the bit (tests/test_probability.py)."""
    lib = library()
    if lib is None:
        return None
    d, u8 = ctypes.c_double, ctypes.c_ubyte
    pos = np.ascontiguousarray(pos, np.float64)
    sig_h = np.ascontiguousarray(sig_h, np.float64)
    sig_v = np.ascontiguousarray(sig_v, np.float64)
    pairs = np.ascontiguousarray(pairs, np.int64)
    near = np.empty(len(pairs), np.uint8)
    rho = None if rho is None else np.ascontiguousarray(rho, np.float64)
    lib.rlstm_pairs_near(len(pairs), pos.shape[1], _ptr(pos, d), _ptr(sig_h, d), _ptr(sig_v, d),
                         _ptr(pairs, ctypes.c_int64), None if rho is None else _ptr(rho, d), float(min_h), float(min_v),
                         float(z), float(div), _ptr(near, u8))
    return near.view(bool)
