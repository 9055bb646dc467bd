"""``evaluate``: every predictor, RLSTM included, on a user's own ADS-B file.

The file is read with :func:`rlstm_utils.sources.read_csv` (column mapping,
units), cleaned with the same rules and log as the notebooks, normalised with
the scaler of the checkpoint's training set, and scored exactly like the
test trajectories of chapters 3-4.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from . import baselines, checkpoints, cleaning, evaluate, metrics, normalise, online, sources
from .normalise import COORDS
from .schema import DataError

NETWORKS = ("lstm", "bilstm", "rnn", "mlp")


def default_checkpoint() -> Path:
    """The last ``adsb-real`` run's models: the history-normalised ones when they exist
    (they do not depend on where the training data were flown), else the default ones."""
    from . import paths

    history = paths.DATA / "history" / "processed" / "adsb-real"
    return history if (history / "scaler.json").exists() else paths.processed_dir("adsb-real")
PHYSICS = ("kf", "cv", "ca")


def evaluate_file(data, out, columns=None, time_unit="s", alt_unit="m", models=None,
                  checkpoint: Path | None = None, online_iters: int = 300, repeats: int = 0,
                  thin_every: int = 1) -> pd.DataFrame:
    """Run the predictors on ``data`` and write ``predictions.csv``, ``summary.csv``
    and ``cleaning_log.csv`` into ``out``. Returns the summary."""
    import sys

    checkpoint = Path(checkpoint) if checkpoint else default_checkpoint()
    print(f"checkpoint: {checkpoint}")
    wanted = list(models or ("rlstm",) + NETWORKS + PHYSICS)
    unknown = set(wanted) - {"rlstm", *NETWORKS, *PHYSICS}
    if unknown:
        raise DataError(f"unknown model(s) {sorted(unknown)}")
    if not (checkpoint / "scaler.json").exists():
        raise FileNotFoundError(f"no trained models in {checkpoint}: run `make report` first, "
                                f"or pass --checkpoint data/processed/<dataset>")
    raw = sources.read_csv(data, columns=columns, time_unit=time_unit, alt_unit=alt_unit)
    clean, clog = cleaning.clean(raw, cleaning.CleaningConfig(thin_every=thin_every, min_points=18))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    clog.table.to_csv(out / "cleaning_log.csv", index=False)
    if clean.empty:
        raise DataError(f"no trajectory of at least 18 points is left after cleaning "
                        f"(see {out / 'cleaning_log.csv'})", file=data)
    frame = normalise.load(checkpoint / "scaler.json")
    if frame.kind == "train":
        z = np.abs(frame.transform(clean[list(COORDS)].to_numpy()).mean(0))
        if z.max() > 5:
            print(
                f"warning: the data lie {z.max():.0f} standard deviations from this checkpoint's training data "
                f"(normalisation 'train', fitted on another region): its networks cannot be expected to "
                f"work here. Use a checkpoint trained with normalisation 'history' (`make report-history`, "
                f"then --checkpoint data/history/processed/adsb-real).", file=sys.stderr)
    lstm, ck = checkpoints.load(checkpoint / "models" / "lstm")
    lstm = lstm.select(range(repeats or lstm.n_copies))
    win = evaluate.make_windows(clean, ck["window"], ck["horizon"], frame)
    networks = {arch: (lstm if arch == "lstm" else checkpoints.load(checkpoint / "models" / arch)[0])
                for arch in wanted if arch in NETWORKS}
    networks = {arch: m.select(range(repeats or m.n_copies)) for arch, m in networks.items()}
    physics = baselines.load(checkpoint / "models" / "physics.json", [m for m in wanted if m in PHYSICS])
    parts = [evaluate.frozen_results(networks, physics, win)] if networks or physics else []
    if "rlstm" in wanted:
        ids = list(dict.fromkeys(clean.traj_id))
        groups = dict(tuple(clean.groupby("traj_id", sort=False)))
        arrays = [frame.windows(groups[i][list(COORDS)].to_numpy(), ck["window"], ck["horizon"]) for i in ids]
        res = online.run(lstm, arrays, ck["seeds"][:lstm.n_copies],
                         online.OnlineConfig(iters=online_iters, window=ck["window"], horizon=ck["horizon"]))
        for r, p in evaluate.online_predictions(res, ids, win).items():
            parts.append(evaluate.score(p, win, "rlstm", r))
    results = pd.concat(parts, ignore_index=True).drop(columns=["dataset", "test_name"], errors="ignore")
    results.to_csv(out / "predictions.csv", index=False)
    a = metrics.axis_summary(results).set_index("model")
    summary = pd.DataFrame({
        "model": a.index,
        "n_predictions": results.groupby("model").size().reindex(a.index).to_numpy(),
        "j3d_geodesic_m": results.groupby("model").j3d_geodesic_m.mean().reindex(a.index).to_numpy(),
        "mae_north_m": a.mae_north.to_numpy(), "mae_east_m": a.mae_east.to_numpy(),
        "mae_up_m": a.mae_up.to_numpy(),
    }).sort_values("j3d_geodesic_m")
    summary.to_csv(out / "summary.csv", index=False)
    return summary
