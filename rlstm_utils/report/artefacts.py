"""What each notebook writes and the next one reads, per dataset.

======================================= ============ ==================
file                                    written by   read by
======================================= ============ ==================
data/raw/<ds>/trajectories.csv          01 (once)    01
data/processed/<ds>/clean.parquet       01           02-05
data/processed/<ds>/split.csv           01           02-05
data/processed/<ds>/cleaning_log.csv    01           you (Store.cleaning_log)
data/processed/<ds>/scaler.json         02           03, 04, evaluate
data/processed/<ds>/models/*.pt|json    03, 04       04, evaluate
reports/results/<ds>/*.parquet|csv      03, 04       05, report
reports/figures/*.png                   01-05        report
======================================= ============ ==================

No notebook depends on another's kernel: each reads these files.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..core import paths
from ..core.errors import ConfigError
from ..data import normalise
from ..data.normalise import COORDS
from ..predictors import baselines


@dataclass
class Store:
    dataset: str
    data_root: str | Path = ""      # "" = the project's data/
    reports_root: str | Path = ""   # "" = the project's reports/

    def __post_init__(self):
        self.data = Path(self.data_root) if self.data_root else paths.DATA
        self.reports = Path(self.reports_root) if self.reports_root else paths.REPORTS

    # folders ---------------------------------------------------------------
    @property
    def raw(self) -> Path:
        return self.data / "raw"

    @property
    def processed(self) -> Path:
        p = self.data / "processed" / self.dataset
        p.mkdir(parents=True, exist_ok=True)
        return p

    @property
    def models(self) -> Path:
        p = self.processed / "models"
        p.mkdir(exist_ok=True)
        return p

    @property
    def results(self) -> Path:
        p = self.reports / "results" / self.dataset
        p.mkdir(parents=True, exist_ok=True)
        return p

    @property
    def figures(self) -> Path:
        p = self.reports / "figures"
        p.mkdir(parents=True, exist_ok=True)
        return p

    # 01 --------------------------------------------------------------------
    def save_clean(self, df, clog, split):
        df.to_parquet(self.processed / "clean.parquet", index=False)
        clog.table.to_csv(self.processed / "cleaning_log.csv", index=False)
        clog.summary.to_csv(self.processed / "cleaning_summary.csv", index=False)
        split.to_csv(self.processed / "split.csv", index=False)

    def clean(self) -> pd.DataFrame:
        return pd.read_parquet(self.processed / "clean.parquet")

    def split(self) -> pd.DataFrame:
        return pd.read_csv(self.processed / "split.csv", dtype={"traj_id": str, "flight_id": str},
                           keep_default_na=False)

    def cleaning_log(self) -> pd.DataFrame:
        return pd.read_csv(self.processed / "cleaning_log.csv")

    def cleaning_summary(self) -> pd.DataFrame:
        return pd.read_csv(self.processed / "cleaning_summary.csv")

    def subset(self, which: str) -> pd.DataFrame:
        """``train``, ``test`` (the paper's 7, in T1..T7 order) or ``extended``."""
        df, sp = self.clean(), self.split()
        if which == "train":
            ids = sp.traj_id[sp.role == "train"]
        elif which == "test":
            ids = sp[sp.paper_test.astype(str) == "True"].sort_values(
                "test_name", key=lambda s: s.str[1:].astype(int)).traj_id
        elif which == "extended":
            ids = sp.traj_id[sp.extended_test.astype(str) == "True"]
        else:
            raise ConfigError(f"unknown subset {which!r}; choose from 'train', 'test', 'extended'")
        order = {t: k for k, t in enumerate(ids)}
        out = df[df.traj_id.isin(order)]
        return out.iloc[np.argsort(out.traj_id.map(order).to_numpy(), kind="stable")]

    def test_names(self) -> dict:
        sp = self.split()
        return dict(zip(sp.traj_id[sp.test_name != ""], sp.test_name[sp.test_name != ""]))

    # 02 --------------------------------------------------------------------
    def save_scaler(self, frame):
        """The normalisation frame (``train`` Z-score or ``history``) as ``scaler.json``."""
        frame.save(self.processed / "scaler.json")

    def scaler(self):
        return normalise.load(self.processed / "scaler.json")

    def arrays(self, which: str, frame=None, window: int = 15, horizon: int = 2):
        """The normalised windows (:class:`~rlstm_utils.data.normalise.TrajectoryWindows`)
        of every trajectory of a subset, and their ids."""
        frame = frame or self.scaler()
        df = self.subset(which)
        ids = list(dict.fromkeys(df.traj_id))
        groups = dict(tuple(df.groupby("traj_id", sort=False)))
        return [frame.windows(groups[i][list(COORDS)].to_numpy(), window, horizon) for i in ids], ids

    # 03 / 04 ---------------------------------------------------------------
    def save_physics(self, physics: dict, horizon: int):
        baselines.save(physics, self.models / "physics.json", horizon)

    def physics(self) -> dict:
        """The motion models with the settings chosen on this dataset's training set."""
        return baselines.load(self.models / "physics.json")

    def save_results(self, name: str, results: pd.DataFrame):
        results.to_parquet(self.results / f"{name}.parquet", index=False)

    def load_results(self, *names) -> pd.DataFrame:
        return pd.concat([pd.read_parquet(self.results / f"{n}.parquet") for n in names],
                         ignore_index=True)

    def save_json(self, name: str, obj):
        (self.results / f"{name}.json").write_text(json.dumps(obj, indent=1, default=float))

    def load_json(self, name: str):
        return json.loads((self.results / f"{name}.json").read_text())
