"""``evaluate`` over partitions of flights, in-process or on Dask, with the outputs of ``user_data`` made atomic."""
from __future__ import annotations

import collections
import contextlib
import hashlib
import logging
import pickle
import sys
import time
from pathlib import Path

import pandas as pd

from ..core.errors import ConfigError, DataError
from ..predictors import registry
from ..studies import mergeable, results_folder, user_data
from . import cluster, cost, inputs, task

log = logging.getLogger(__name__)



def wants_scale(data, scheduler=None, partition_flights=None) -> bool:
    """Whether ``evaluate`` takes the partitioned path: a scheduler or a partition size was given,
    or ``data`` is a folder or a glob (a single file with neither runs in-process as before)."""
    return scheduler is not None or partition_flights is not None or not Path(str(data)).is_file()


def _setup(checkpoint: Path | None, cfg):
    """The predictors (built once, in the client) and the checkpoint's frame, window and horizon."""
    from ..learning import checkpoints

    wanted = list(cfg.models or user_data.default_models(checkpoint is not None))
    for name in wanted:
        registry.get(name)
    frame, window, horizon = None, 15, 2
    if checkpoint is not None:
        frame = checkpoints.load_scaler(checkpoint / "scaler.json")
        _, ck = checkpoints.load(checkpoint / "models" / "lstm")
        window, horizon = ck["window"], ck["horizon"]
        if cfg.repeats is not None and cfg.repeats > ck["n_copies"]:
            raise ConfigError(f"--repeats {cfg.repeats}: the checkpoint {checkpoint} holds {ck['n_copies']} "
                              f"pretrained copies; choose 1..{ck['n_copies']} or leave it out for all")
    predictors = user_data.build_predictors(checkpoint, wanted, cfg, frame, cfg.formulation)
    for p in predictors:
        if hasattr(p, "progress"):
            p.progress = False                 # one bar over partitions, not one per predictor and task
    return predictors, frame, window, horizon


def _progress(iterable, total: int, enabled: bool, desc: str = "partitions"):
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="task", disable=not enabled, file=sys.stderr,
                mininterval=1.0)


def ship_models(client, predictors):
    """The predictors' pickle as one Dask task: the models travel once; each worker unpickles them
    once and keeps them (task.load_models); a worker that dies gets them again with its recomputed
    partitions. The same predictors give the same key, so they are shipped once however often asked."""
    blob = pickle.dumps(predictors)
    return client.submit(lambda b: b, blob, key=f"rlstm-models-{hashlib.sha256(blob).hexdigest()[:16]}")


def submit_partitions(client, parts, models, cfg, window, horizon, frame, origin, prefix: str = "rlstm-partition",
                      **options):
    """One task per partition (:func:`task.evaluate_partition`, with ``options``), keyed
    ``{prefix}-NNNNN-{flights hash}``."""
    return [client.submit(task.evaluate_partition, part, models, cfg, window, horizon, frame, origin, **options,
                          key=f"{prefix}-{part.number:05d}-{hashlib.sha256(repr(part.flights).encode()).hexdigest()[:12]}",
                          pure=False) for part in parts]


def index_files(files, cfg, client) -> list[dict]:
    """:func:`inputs.index_file` of every file, on the cluster when there is one."""
    if client is None:
        return [inputs.index_file(f, cfg.columns, cfg.time_unit) for f in files]
    return client.gather(client.map(inputs.index_file, [str(f) for f in files], columns=cfg.columns,
                                    time_unit=cfg.time_unit, pure=False))


AHEAD_PER_WORKER = 4        # partitions submitted ahead of the results, per worker (and at least MIN_AHEAD)
MIN_AHEAD = 16


def ahead(client) -> int:
    """How many partitions may be on the cluster at once: enough to keep every worker busy, few enough that
    the scheduler (in this process with ``--scheduler local``) holds a bounded number of tasks."""
    return max(MIN_AHEAD, AHEAD_PER_WORKER * cluster.n_workers(client))


def _gather(parts, predictors, cfg, frame, window, horizon, origin, client, progress: bool, on_result,
            total: int | None = None, **options):
    """Run every partition (:func:`task.evaluate_partition` with ``options``); ``on_result(stats)`` as
    each finishes (in any order). ``parts``: a list or an iterator of partitions (``total`` of them);
    on a cluster they are submitted as results come back, at most :func:`ahead` at a time, and each
    is let go of once submitted."""
    total = len(parts) if total is None else total
    parts = iter(parts)
    if client is None:
        for part in _progress(parts, total, progress):
            on_result(task.evaluate_partition(part, predictors, cfg, window, horizon, frame, origin, **options))
        return
    from dask.distributed import as_completed

    models = ship_models(client, predictors)
    running = set()

    def submit(n: int) -> list:
        futs = submit_partitions(client, [p for _, p in zip(range(n), parts)], models, cfg, window, horizon,
                                 frame, origin, **options)
        running.update(futs)
        return futs

    try:
        pending = as_completed(submit(ahead(client)))
        for fut in _progress(pending, total, progress):
            running.discard(fut)
            on_result(fut.result())
            fut.release()
            for new in submit(max(0, ahead(client) - len(running))):
                pending.add(new)
    except BaseException:
        client.cancel(list(running) + [models], force=True)
        raise


def _drain(queue: collections.deque):
    """The items of ``queue``, each removed from it as it is taken."""
    while queue:
        yield queue.popleft()


class CleaningLogs:
    """The partitions' cleaning logs, concatenated at the end in partition order. A log without rows (most
    partitions of clean data) is kept once per set of column types: it adds no row to the concatenation,
    and a copy of one already there changes none of its column types."""

    def __init__(self):
        self.tables: dict = {}
        self.empty: dict = {}

    def add(self, number: int, table: pd.DataFrame) -> None:
        if len(table):
            self.tables[number] = table
        else:
            self.empty.setdefault(tuple(map(str, table.dtypes)), table)

    def table(self) -> pd.DataFrame:
        """The logs of every partition, in partition order, each partition's rows in its own order
        (sort with :func:`task.sort_log`)."""
        return pd.concat([*self.empty.values(), *(self.tables[k] for k in sorted(self.tables))], ignore_index=True)


def evaluate_partitioned(data, out, cfg=None, overwrite: bool = False, command=None, scheduler: str | None = None,
                         workers: int | None = None, partition_flights: int | None = None, progress: bool = True,
                         client=None, predictions: bool = True) -> tuple[pd.DataFrame, dict]:
    """``evaluate`` on a file, a folder or a glob of CSV/Parquet files, in partitions of
    ``partition_flights`` whole flights, in-process (``scheduler`` None) or on Dask.

    Writes ``predictions/part-NNNNN.parquet`` (one per partition with results, rows sorted as
    ``predictions.csv`` is), ``summary.csv``, ``cleaning_log.csv`` and ``run.json`` (with the
    partitions, the measured cost and the cluster-size estimate) into ``out``, atomically as
    :func:`rlstm_utils.studies.user_data.evaluate_file` does. ``client``: an existing
    ``dask.distributed.Client`` (then ``scheduler`` only names it in ``run.json``).

    The client keeps no prediction rows: each partition's rows are written to its Parquet part as
    they arrive (or, with ``predictions=False``, not sent back at all: no ``predictions/``), and
    ``summary.csv`` is merged from each partition's exact sums (:mod:`rlstm_utils.studies.mergeable`),
    the same bits as the in-process summary whatever the partitioning and the order of completion.
    Returns ``(summary, run record)``."""
    from .. import __version__
    from ..core.config import EvalConfig
    from ..studies import default_model

    cfg = cfg or EvalConfig()
    cluster.check_cluster(scheduler, workers, client)
    partition_flights = partition_flights or inputs.DEFAULT_PARTITION_FLIGHTS
    files = inputs.discover(data)
    out = results_folder.check(out, overwrite)
    checkpoint = user_data.trained(cfg.checkpoint)
    record = dict(command=list(sys.argv) if command is None else list(command), version=__version__,
                  default_model=str(default_model.default_location(cfg.formulation)),
                  data=dict(path=str(data), files=[]),
                  checkpoint=dict(path=str(checkpoint.resolve()) if checkpoint else None,
                                  files=user_data._checkpoint_files(checkpoint) if checkpoint else {}),
                  config=cfg.to_dict(), started=results_folder.now(), ended=None, outcome=None,
                  scale=dict(scheduler=scheduler, partition_flights=partition_flights, predictions=predictions))
    with results_folder.writing(out, record) as tmp:
        log.info("checkpoint: %s", checkpoint or "none (this project's learned predictor and the motion models)")
        predictors, frame, window, horizon = _setup(checkpoint, cfg)
        start = time.perf_counter()
        with contextlib.nullcontext(client) if client is not None else cluster.connect(scheduler, workers) as cl:
            if cl is not None:
                cl.run(cluster.warm_up)        # imports on every worker, so the first partitions are not charged
            tic = time.perf_counter()
            record["scale"]["startup_s"] = round(tic - start, 3)
            indexes = index_files(files, cfg, cl)
            record["data"]["files"] = [dict(path=str(Path(ix["path"]).resolve()), sha256=ix["sha256"], rows=ix["rows"])
                                       for ix in indexes]
            if len(files) == 1:
                record["data"]["sha256"] = indexes[0]["sha256"]
            origin = inputs.time_origin(indexes) if cfg.time_unit == "datetime" else None
            parts = inputs.plan(indexes, partition_flights)
            for ix in indexes:
                del ix["flights"]             # the partitions hold the flights now
            if not parts:
                raise DataError("no flight in the input", file=data)
            n_workers, n_parts = cluster.n_workers(cl), len(parts)
            log.info("%d flights in %d files: %d partitions of up to %d flights on %s",
                     sum(len(p.flights) for p in parts), len(files), n_parts, partition_flights,
                     "this process" if cl is None else f"{n_workers} worker(s) at {cl.scheduler.address}")
            if predictions:
                (tmp / "predictions").mkdir()
            # per partition the client keeps only its cost record: the logs without rows once, the sums added
            # up as they come (exact integers: any order gives the same bits)
            stats, logs, merged, warned = [], CleaningLogs(), {}, set()

            def on_result(res):
                for w in res.pop("warnings"):
                    if w not in warned:
                        warned.add(w)
                        log.warning("%s", w)
                logs.add(res["number"], res.pop("cleaning_log"))
                results = res.pop("results")
                if results is not None and len(results):          # written now and released: no rows kept
                    results.to_parquet(tmp / "predictions" / f"part-{res['number']:05d}.parquet", index=False)
                del results
                if res["sums"]:
                    merged.update(mergeable.merge([merged, res["sums"]]))
                del res["sums"]
                stats.append(res)

            queue = collections.deque(parts)
            del parts                          # each partition let go of once it has been submitted
            _gather(_drain(queue), predictors, cfg, frame, window, horizon, origin, cl, progress, on_result,
                    total=n_parts, summary=True, rows=predictions)
            wall = time.perf_counter() - tic
        clog = task.sort_log(logs.table())
        clog.to_csv(tmp / "cleaning_log.csv", index=False)
        if not merged:
            raise DataError(f"no trajectory of at least 18 points after cleaning (see {out / 'cleaning_log.csv'})",
                            file=data)
        summary = mergeable.finish(merged).assign(formulation=cfg.formulation)
        summary.to_csv(tmp / "summary.csv", index=False)
        measured = cost.measure(sorted(stats, key=lambda s: s["number"]), wall, n_workers)
        table = cost.estimate(measured)
        record["scale"].update(workers=n_workers, partitions=n_parts, cost=measured, estimate=table,
                               per_partition=[{k: (round(v, 3) if isinstance(v, float) else v) for k, v in s.items()}
                                              for s in sorted(stats, key=lambda s: s["number"])])
        record.update(outcome="ok", n_predictions=int(summary.n_predictions.sum()),
                      n_invalid=int(summary.n_invalid.sum()))
    return summary, record


def read_predictions(out) -> pd.DataFrame:
    """Every partition's predictions of a partitioned run, in one table sorted as ``predictions.csv``."""
    parts = sorted(Path(out, "predictions").glob("part-*.parquet"))
    df = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)
    return task.sort_results(df, list(dict.fromkeys(df.model)))
