"""Threads for small linear algebra.

The live service predicts a few dozen tracks per batch. For matrices that small, a multi-threaded BLAS
spends its time waking its threads, and on a loaded machine (another process on the other core) a
product of 18 rows took 47 ms instead of 0.3 ms. :func:`one_blas_thread` runs a block with BLAS on one
thread (``threadpoolctl``); the results are the same, only the time changes.
"""
from __future__ import annotations

from contextlib import nullcontext

_controller = None


def one_blas_thread():
    """A context manager in which NumPy's BLAS uses one thread (a no-op without ``threadpoolctl``)."""
    global _controller
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:                    # pragma: no cover - pinned in requirements.txt
        return nullcontext()
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")


__all__ = ["one_blas_thread"]
