"""Train/test split by flight: no flight contributes to both sides.

The paper uses 67 training and 7 test trajectories, test ones with more than
25 points and training ones with more than 20. We reproduce that and keep an
*extended* test set: every qualifying trajectory of every held-out flight
(the 7 included), for tighter statistics.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..core.errors import DataError


def split_by_flight(df: pd.DataFrame, n_train: int = 67, n_test: int = 7,
                    min_train_points: int = 21, min_test_points: int = 26,
                    seed: int = 0, test_only=()) -> pd.DataFrame:
    """Assign each trajectory to ``train``, ``test`` or ``unused``.

    Flights are shuffled with ``seed``; whole flights go to training until it
    holds ``n_train`` trajectories (the last flight's surplus is ``unused``:
    it cannot be tested on without leaking). The rest of the flights are held
    out; ``n_test`` of their trajectories (from different flights where
    possible) form the paper's test set. Returns one row per trajectory:
    ``traj_id, flight_id, n_points, role`` (train/test/unused) and
    ``paper_test`` / ``extended_test`` flags.

    ``test_only``: flights that are always held out (``uav-sim``'s missions beyond the paper's
    74). They are left out of the shuffle and come after the other held-out flights, so the
    training set and T1..T7 are the same with or without them; they join the extended test set.
    """
    sizes = df.groupby("traj_id", sort=False).agg(flight_id=("flight_id", "first"),
                                                  n_points=("t", "size")).reset_index()
    rng = np.random.default_rng(seed)
    forced = set(map(str, test_only))
    flights = sizes.flight_id.drop_duplicates()
    later = flights[flights.isin(forced)].tolist()
    flights = flights[~flights.isin(forced)].to_numpy()
    flights = flights[rng.permutation(len(flights))]
    role = pd.Series("unused", index=sizes.index)
    n_have, held_out = 0, []
    for f in flights:
        rows = sizes.index[sizes.flight_id == f]
        ok = rows[sizes.loc[rows, "n_points"] >= min_train_points]
        if n_have < n_train:
            take = ok[: n_train - n_have]
            role[take] = "train"
            n_have += len(take)
        else:
            held_out.append(f)
    held_out += later
    test_ok = sizes.flight_id.isin(held_out) & (sizes.n_points >= min_test_points)
    role[test_ok] = "test"
    out = sizes.assign(role=role, extended_test=test_ok, paper_test=False)
    # the paper's 7: round-robin over held-out flights so no single flight dominates
    candidates = out[test_ok]
    picked, by_flight = [], {f: list(g.index) for f, g in candidates.groupby("flight_id", sort=False)}
    order = [f for f in held_out if f in by_flight]
    while len(picked) < n_test and any(by_flight.values()):
        for f in order:
            if by_flight[f] and len(picked) < n_test:
                picked.append(by_flight[f].pop(0))
    out.loc[picked, "paper_test"] = True
    if n_have < n_train or len(picked) < n_test:
        import warnings
        warnings.warn(f"only {n_have} training / {len(picked)} test trajectories available "
                      f"(asked for {n_train} / {n_test})", stacklevel=2)
    # T1..T7 naming follows the order they were picked
    out["test_name"] = ""
    out.loc[picked, "test_name"] = [f"T{i + 1}" for i in range(len(picked))]
    return out


def check_no_leak(split: pd.DataFrame) -> None:
    """Raise if any flight has trajectories on both sides."""
    train = set(split.flight_id[split.role == "train"])
    test = set(split.flight_id[split.extended_test])
    both = train & test
    if both:
        raise DataError(f"flights in both train and test: {sorted(both)[:5]}")
