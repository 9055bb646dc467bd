"""Sweeps: ``evaluate``'s protocol for a grid of settings, on one scheduler.

A grid maps :class:`~rlstm_utils.core.config.EvalConfig` settings to lists of values; every combination
(the cartesian product, in the grid's order, the last setting changing fastest) is one *setting*.
Each (setting, partition) pair is one task on the same client, so settings and flights both run in
parallel, and each task is the function ``evaluate`` runs on a partition
(:func:`rlstm_utils.scale.task.evaluate_partition`) with that setting's predictors. Hence a
setting's rows are the same bits as ``evaluate`` with that setting alone (``docs/scale.md``).

What :func:`sweep` writes into ``out``, atomically as ``evaluate`` does:

* ``predictions/setting-SSS/part-NNNNN.parquet``: a ``setting`` number and one column per swept
  setting, then the columns of ``predictions.csv`` (read back whole with :func:`read_sweep`);
* ``sweep_summary.csv``: per setting and model, ``evaluate``'s ``summary.csv`` plus the spread of
  the mean geodesic 3D error across repeats (``n_repeats``, ``j3d_geodesic_m_repeat_std``);
* ``cleaning_log.csv`` (with the swept settings' columns) and ``run.json``.

Memory: the client holds no prediction rows. Each task's rows are written to Parquet as the task
finishes and then released; each setting's summary is merged from its tasks' exact sums
(:mod:`rlstm_utils.studies.mergeable`), as ``evaluate``'s is.
"""
from __future__ import annotations

import contextlib
import itertools
import logging
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import pandas as pd

from ..core import validate
from ..core.config import EvalConfig
from ..core.errors import ConfigError, DataError
from ..data import cleaning
from ..predictors import registry
from ..studies import mergeable, results_folder, user_data
from . import cluster, cost, inputs, run, task

log = logging.getLogger(__name__)

SWEEPABLE = ("models", "checkpoint", "online_iters", "repeats", "thin_every", "formulation")
READING = ("columns", "time_unit", "alt_unit")      # how the files are read: one value for the whole sweep
HINTS = {"window": "the window and horizon are the checkpoint's (its networks were trained for them); "
                   "sweep checkpoint over checkpoints trained with each window",
         "horizon": "the window and horizon are the checkpoint's; sweep checkpoint instead"}


# -- the grid ---------------------------------------------------------------------------------------

def base_config(base) -> EvalConfig:
    """``base`` as an :class:`EvalConfig`: one already, a dict of its fields, or None (the defaults)."""
    if base is None or isinstance(base, EvalConfig):
        return base or EvalConfig()
    if not isinstance(base, dict):
        raise ConfigError(f"the sweep's base must be an EvalConfig or a dict of settings, not {type(base).__name__}")
    known = [f.name for f in fields(EvalConfig)]
    unknown = [k for k in base if k not in known]
    if unknown:
        raise ConfigError(f"unknown setting {unknown[0]!r} in the sweep's base; EvalConfig has {', '.join(known)}")
    return EvalConfig(**base)


def _value(name: str, value):
    """One grid value as the EvalConfig field wants it, checked with ``evaluate``'s option rules."""
    if name == "models":
        names = tuple(n.strip() for n in value.split(",")) if isinstance(value, str) else tuple(value)
        if not names or not all(isinstance(n, str) and n for n in names):
            raise ConfigError(f"sweep setting 'models': {value!r} is not a list of predictor names")
        for n in names:
            registry.get(n)                   # unknown: a ConfigError listing the known ones
        return names
    if name == "checkpoint":
        return None if value is None else Path(value)
    rule = validate.option_rule("evaluate", name)
    if rule is not None and not rule.ok(value):
        raise ConfigError(f"sweep setting {name!r} must be {rule.text}, not {value!r}")
    return value


def expand(grid: dict, base=None) -> list[tuple[dict, EvalConfig]]:
    """Every combination of ``grid`` (setting name -> list of values) applied to ``base``:
    ``[(values, config), ...]`` in product order, the last setting changing fastest.

    A name that is not a sweepable EvalConfig setting, a value it does not allow, an empty list or
    a value listed twice is a :class:`ConfigError` naming the setting.

    >>> [v for v, _ in expand({"online_iters": [50, 100], "thin_every": [1, 2]})]   # doctest: +NORMALIZE_WHITESPACE
    [{'online_iters': 50, 'thin_every': 1}, {'online_iters': 50, 'thin_every': 2},
     {'online_iters': 100, 'thin_every': 1}, {'online_iters': 100, 'thin_every': 2}]
    """
    base = base_config(base)
    if not isinstance(grid, dict) or not grid:
        raise ConfigError("the sweep's grid must be a non-empty dict: setting name -> list of values")
    values = {}
    for name, options in grid.items():
        if name in READING:
            raise ConfigError(f"sweep setting {name!r} says how the files are read and is the same for every "
                              f"setting; set it in the base config")
        if name not in SWEEPABLE:
            hint = HINTS.get(name, f"the sweepable settings are {', '.join(SWEEPABLE)}")
            raise ConfigError(f"unknown sweep setting {name!r}: {hint}")
        if isinstance(options, (str, bytes, dict)) or not hasattr(options, "__iter__"):
            raise ConfigError(f"sweep setting {name!r}: give a list of values, not {options!r}")
        options = [_value(name, v) for v in options]
        if not options:
            raise ConfigError(f"sweep setting {name!r} has no values")
        twice = next((v for k, v in enumerate(options) if v in options[:k]), None)
        if twice is not None or options.count(None) > 1:
            raise ConfigError(f"sweep setting {name!r} lists {label(twice)!r} twice")
        values[name] = options
    out = []
    for combo in itertools.product(*values.values()):
        chosen = dict(zip(values, combo))
        try:
            out.append((chosen, replace(base, **chosen)))
        except ConfigError as exc:
            raise ConfigError(f"sweep setting {chosen}: {exc}") from None
    return out


def label(value):
    """A swept value as a table cell: names joined by commas, paths as text."""
    if isinstance(value, tuple):
        return ",".join(value)
    if isinstance(value, Path):
        return str(value)
    return value


def _columns(number: int, chosen: dict) -> dict:
    return {"setting": number, **{k: label(v) for k, v in chosen.items()}}


# -- running it -------------------------------------------------------------------------------------

def _run_tasks(jobs, parts, origin, client, progress: bool, on_result) -> None:
    """Every (setting, partition) task; ``on_result(setting, stats)`` as each finishes (in any order).
    ``jobs``: per setting, ``(config, predictors, frame, window, horizon)``."""
    total = len(jobs) * len(parts)
    if client is None:
        with run._progress(None, total, progress, "sweep") as bar:
            for s, (cfg, predictors, frame, window, horizon) in enumerate(jobs):
                for part in parts:
                    on_result(s, task.evaluate_partition(part, predictors, cfg, window, horizon, frame, origin,
                                                         summary=True))
                    bar.update()
        return
    from dask.distributed import as_completed

    models = [run.ship_models(client, predictors) for _, predictors, *_ in jobs]
    work = ((s, part) for s in range(len(jobs)) for part in parts)     # setting-major: the order they run
    owner, running = {}, set()

    def submit(n: int) -> list:                  # at most run.ahead(client) tasks on the cluster at once
        futs = []
        for s, part in itertools.islice(work, n):
            cfg, _, frame, window, horizon = jobs[s]
            futs += run.submit_partitions(client, [part], models[s], cfg, window, horizon, frame, origin,
                                          prefix=f"rlstm-sweep-{s:03d}-partition", summary=True)
            owner[futs[-1].key] = s
        running.update(futs)
        return futs

    try:
        pending = as_completed(submit(run.ahead(client)))
        for fut in run._progress(pending, total, progress, "sweep"):
            running.discard(fut)
            on_result(owner.pop(fut.key), fut.result())
            fut.release()
            for new in submit(max(0, run.ahead(client) - len(running))):
                pending.add(new)
    except BaseException:
        client.cancel(list(running) + models, force=True)
        raise


def repeat_spread(sums: dict) -> pd.DataFrame:
    """Per model: the repeats and the standard deviation across them of the mean geodesic 3D
    error (NaN with one repeat, as motion models have), from merged sums (:mod:`.mergeable`)."""
    per = mergeable.repeat_means(sums).groupby(level="model")
    return pd.DataFrame({"n_repeats": per.size(), "j3d_geodesic_m_repeat_std": per.std(ddof=1)})


def summarise_setting(sums: dict, cfg: EvalConfig, columns: dict) -> pd.DataFrame:
    """``evaluate``'s ``summary.csv`` of one setting's merged sums, its repeat spread, and the setting's
    columns."""
    summary = mergeable.finish(sums).assign(formulation=cfg.formulation)
    summary = summary.join(repeat_spread(sums), on="model")
    summary = summary.drop(columns=[c for c in columns if c in summary])
    return pd.concat([pd.DataFrame(columns, index=summary.index), summary], axis=1)


def _parts(folder: Path, setting: int) -> list[Path]:
    return sorted((folder / f"setting-{setting:03d}").glob("part-*.parquet"))


def sweep(data, grid: dict, base=None, *, out, scheduler: str | None = None, workers: int | None = None,
          partition_flights: int | None = None, client=None, overwrite: bool = False, progress: bool = True,
          command=None) -> pd.DataFrame:
    """``evaluate`` on ``data`` (a file, a folder or a glob, as ``evaluate --data`` takes) for every
    setting of ``grid`` over ``base`` (an :class:`EvalConfig`, a dict of its settings, or None), in
    partitions of ``partition_flights`` whole flights, on one scheduler for the whole sweep: none
    (in this process), ``"local"`` (a LocalCluster of ``workers``) or an address; or an existing
    ``client``. Writes the module's outputs into ``out`` and returns the summary table
    (``sweep_summary.csv``); :func:`read_sweep` reads the predictions back."""
    from .. import __version__
    from ..studies import default_model

    base = base_config(base)
    settings = expand(grid, base)
    cluster.check_cluster(scheduler, workers, client)
    partition_flights = partition_flights or inputs.DEFAULT_PARTITION_FLIGHTS
    files = inputs.discover(data)
    out = results_folder.check(out, overwrite)
    for _, cfg in settings:
        user_data.trained(cfg.checkpoint)
    columns = [_columns(s, chosen) for s, (chosen, _) in enumerate(settings)]
    record = dict(command=list(sys.argv) if command is None else list(command), version=__version__,
                  default_model=str(default_model.default_location(base.formulation)),
                  data=dict(path=str(data), files=[]),
                  config=base.to_dict(), grid={k: list(dict.fromkeys(label(c[k]) for c, _ in settings)) for k in grid},
                  settings=[dict(c, config=cfg.to_dict()) for c, (_, cfg) in zip(columns, settings)],
                  started=results_folder.now(), ended=None, outcome=None,
                  scale=dict(scheduler=scheduler, partition_flights=partition_flights))
    with results_folder.writing(out, record) as tmp:
        # every setting's predictors first: a bad checkpoint or --repeats fails before any work
        jobs = [(cfg, *run._setup(Path(cfg.checkpoint) if cfg.checkpoint else None, cfg)) for _, cfg in settings]
        start = time.perf_counter()
        with contextlib.nullcontext(client) if client is not None else cluster.connect(scheduler, workers) as cl:
            if cl is not None:
                cl.run(cluster.warm_up)
            tic = time.perf_counter()
            record["scale"]["startup_s"] = round(tic - start, 3)
            indexes = run.index_files(files, base, cl)
            record["data"]["files"] = [dict(path=str(Path(ix["path"]).resolve()), sha256=ix["sha256"], rows=ix["rows"])
                                       for ix in indexes]
            origin = inputs.time_origin(indexes) if base.time_unit == "datetime" else None
            parts = inputs.plan(indexes, partition_flights)
            if not parts:
                raise DataError("no flight in the input", file=data)
            n_workers = cluster.n_workers(cl)
            log.info("%d settings x %d partitions of up to %d flights = %d tasks on %s", len(jobs), len(parts),
                     partition_flights, len(jobs) * len(parts),
                     "this process" if cl is None else f"{n_workers} worker(s) at {cl.scheduler.address}")
            stats, logs, sums, warned = [], [], {}, set()

            def on_result(s, res):
                for w in res.pop("warnings"):
                    if w not in warned:
                        warned.add(w)
                        log.warning("%s", w)
                logs.append((s, res["number"], res.pop("cleaning_log")))
                results = res.pop("results")
                if results is not None and len(results):     # written now, so the client keeps no rows
                    folder = tmp / "predictions" / f"setting-{s:03d}"
                    folder.mkdir(parents=True, exist_ok=True)
                    tidy = pd.concat([pd.DataFrame(columns[s], index=results.index), results], axis=1)
                    tidy.to_parquet(folder / f"part-{res['number']:05d}.parquet", index=False)
                del results
                if res["sums"]:
                    sums[(s, res["number"])] = res["sums"]
                del res["sums"]
                stats.append(dict(res, setting=s))

            _run_tasks(jobs, parts, origin, cl, progress, on_result)
            wall = time.perf_counter() - tic
        clogs = []
        for s in range(len(jobs)):                             # evaluate's log per setting, with its columns
            t = task.sort_log(pd.concat([t for k, _, t in sorted(logs, key=lambda x: x[:2]) if k == s],
                                        ignore_index=True))
            t = t.astype({c: float for c in cleaning.WHERE if c in t})    # a setting that dropped no report: NaN
            clogs.append(pd.concat([pd.DataFrame(columns[s], index=t.index), t], axis=1))
        pd.concat(clogs, ignore_index=True).to_csv(tmp / "cleaning_log.csv", index=False)
        summaries = []
        for s, (cfg, *_) in enumerate(jobs):                 # no rows: each setting's merged sums
            mine_sums = [sums[k] for k in sorted(sums) if k[0] == s]
            mine = [st for st in stats if st["setting"] == s]
            record["settings"][s].update(n_predictions=0, model_iterations=sum(st["model_iterations"] for st in mine),
                                         task_s=round(sum(st["seconds"] for st in mine), 3))
            if not mine_sums:
                log.warning("setting %s: no trajectory of at least 18 points after cleaning", columns[s])
                continue
            merged = mergeable.merge(mine_sums)
            summaries.append(summarise_setting(merged, cfg, columns[s]))
            record["settings"][s]["n_predictions"] = int(sum(r["n"] for r in merged.values()))
        if not summaries:
            raise DataError(f"no trajectory of at least 18 points after cleaning in any setting "
                            f"(see {out / 'cleaning_log.csv'})", file=data)
        summary = pd.concat(summaries, ignore_index=True)
        summary.to_csv(tmp / "sweep_summary.csv", index=False)
        measured = cost.measure(sorted(stats, key=lambda st: (st["setting"], st["number"])), wall, n_workers)
        record["scale"].update(workers=n_workers, partitions=len(parts), tasks=len(stats), cost=measured)
        record.update(outcome="ok", n_predictions=int(summary.n_predictions.sum()))
    return summary


def read_sweep(out, setting: int | None = None) -> pd.DataFrame:
    """The predictions of a sweep in ``out``: every setting's (in setting order, each sorted as
    ``predictions.csv``), or only ``setting``'s. The whole table is in memory: for a large sweep,
    read one setting at a time."""
    folder = Path(out) / "predictions"
    numbers = [setting] if setting is not None else sorted(int(p.name.split("-")[1]) for p in
                                                          folder.glob("setting-*"))
    tables = []
    for s in numbers:
        files = _parts(folder, s)
        if not files:
            raise DataError(f"no predictions of setting {s}", file=folder)
        df = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
        tables.append(task.sort_results(df, list(dict.fromkeys(df.model))))
    return pd.concat(tables, ignore_index=True)
