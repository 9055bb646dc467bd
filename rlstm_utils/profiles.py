"""Named settings. ``paper`` is the paper's protocol; ``quick`` runs in seconds (tests).

A notebook parameter left at ``0`` (or ``None``) takes its profile's value;
any other value given explicitly (``papermill -p epochs 3``) wins.
"""
from __future__ import annotations

PROFILES = {
    "paper": dict(
        epochs=2,             # e: passes over the training set
        iters_per_traj=300,   # k: Adam iterations per training trajectory per epoch
        online_iters=300,     # k: Adam iterations per received point (RLSTM)
        repeats=10,           # independent seeds, pretraining included
        lr=0.01,              # Adam learning rate
        window=15,            # input points
        horizon=2,            # predicted points
        n_train=67,           # training trajectories
        n_test=7,             # the paper's test trajectories T1..T7
        sim_trajectories=74,  # uav-sim corpus size
    ),
    "quick": dict(
        epochs=1, iters_per_traj=10, online_iters=5, repeats=2, lr=0.01, window=15, horizon=2,
        n_train=67, n_test=7, sim_trajectories=74,
    ),
}


def resolve(profile: str, **overrides) -> dict:
    """The profile's settings with every override that is not ``None`` or 0 applied.

    >>> resolve("quick", repeats=3)["repeats"]
    3
    """
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose from {sorted(PROFILES)}")
    cfg = dict(PROFILES[profile])
    unknown = set(overrides) - set(cfg)
    if unknown:
        raise ValueError(f"unknown setting(s) {sorted(unknown)}")
    cfg.update({k: v for k, v in overrides.items() if v is not None and v != 0})
    return cfg
