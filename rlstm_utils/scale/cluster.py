"""``--scheduler``: none (in-process), ``local`` (a LocalCluster here) or ``tcp://HOST:PORT`` (a running cluster)."""
from __future__ import annotations

import contextlib
import logging
import os

from ..core.errors import ConfigError

DEFAULT_LOCAL_WORKERS = 2


def check_scheduler(scheduler: str | None) -> str | None:
    if scheduler is None or scheduler == "local":
        return scheduler
    if "://" not in scheduler:
        raise ConfigError(f"--scheduler must be local or an address such as tcp://HOST:8786, not {scheduler!r}")
    return scheduler


def check_cluster(scheduler: str | None, workers: int | None, client=None) -> None:
    """``--scheduler`` and ``--workers`` together: a ConfigError in one line for what does not fit."""
    check_scheduler(scheduler)
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be an integer >= 1, not {workers}")
    if workers is not None and scheduler != "local" and client is None:
        raise ConfigError("--workers sizes a --scheduler local cluster; a running cluster has the workers it has")


@contextlib.contextmanager
def connect(scheduler: str | None, workers: int | None = None):
    """A ``dask.distributed.Client`` for ``scheduler`` (None: yields None, nothing is started).

    ``local``: a ``LocalCluster`` of ``workers`` (default 2) worker processes of one thread each,
    native kernels on one thread each (``RLSTM_THREADS=1``), no dashboard; closed on exit.
    An address: the cluster running there (``dask scheduler`` / ``dask worker``), left running."""
    check_scheduler(scheduler)
    if scheduler is None:
        yield None
        return
    from dask.distributed import Client, LocalCluster

    for name in ("distributed", "distributed.core", "distributed.http.proxy", "distributed.worker",
                 "distributed.nanny", "distributed.scheduler"):
        logging.getLogger(name).setLevel(logging.ERROR)   # after the import: it sets them to INFO

    cluster = None
    try:
        if scheduler == "local":
            n = workers or DEFAULT_LOCAL_WORKERS
            env = {"RLSTM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
            if os.environ.get("RLSTM_CACHE"):
                env["RLSTM_CACHE"] = os.environ["RLSTM_CACHE"]
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   env=env, silence_logs=logging.ERROR)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"--scheduler {scheduler}: cannot reach the scheduler ({exc})") from None
        try:
            yield client
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


def warm_up() -> None:
    """Run on every worker before the partitions: the imports a partition needs (torch, the kernels)."""
    from ..learning import native
    from . import task  # noqa: F401

    native.library()


def n_workers(client) -> int:
    """Workers of the cluster now (the cost estimate's denominator); 1 in-process."""
    if client is None:
        return 1
    return max(1, sum(client.nthreads().values()))
