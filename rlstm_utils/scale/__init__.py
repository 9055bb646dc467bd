"""Beyond one machine: ``evaluate`` over partitions of whole flights, in-process or on Dask.

* :mod:`.inputs` -- a file, a folder or a glob of CSV/Parquet files, indexed and split into
  partitions of whole flights (a new Parquet reader beside :func:`rlstm_utils.data.sources.read_csv`);
* :mod:`.task` -- one partition: cleaning and every predictor in lockstep, as ``evaluate`` does;
* :mod:`.cluster` -- ``--scheduler``: none, ``local`` (a ``LocalCluster``) or ``tcp://HOST:PORT``;
* :mod:`.run` -- the orchestration: models shipped once, a progress bar, atomic outputs
  (``predictions/part-*.parquet``, ``summary.csv``, ``cleaning_log.csv``, ``run.json``);
* :mod:`.cost` -- model-iterations per second and the cluster size an archive needs;
* :mod:`.sweep` -- the same protocol for a grid of settings on one scheduler
  (``from rlstm_utils.scale.sweep import sweep, read_sweep``; not re-exported here, so the
  module's name is not shadowed by its function).

Results do not depend on where or in how many partitions they ran (``docs/scale.md``).
"""
from .run import evaluate_partitioned, read_predictions, wants_scale

__all__ = ["evaluate_partitioned", "read_predictions", "wants_scale"]
