"""Named settings. ``paper`` is the paper's protocol; ``quick`` runs in seconds (tests).

:func:`resolve` returns a frozen :class:`~rlstm_utils.core.config.Settings`; an
override that is ``None`` is "not given" and keeps the profile's value.
Notebook parameters use 0 for "the profile's value": :func:`from_parameters`
turns them into overrides, in one place.
"""
from __future__ import annotations

from .config import OnlineConfig, Settings, TrainConfig
from .errors import ConfigError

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
        sim_extra_test=15,    # more uav-sim missions, held out (extended test set only; beyond the paper)
    ),
    "quick": dict(
        epochs=1, iters_per_traj=10, online_iters=5, repeats=2, lr=0.01, window=15, horizon=2,
        n_train=67, n_test=7, sim_trajectories=74, sim_extra_test=3,
    ),
}


def values(profile: str, **overrides) -> dict:
    """The flat settings of ``profile`` with every override that is not ``None`` applied."""
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; choose from {sorted(PROFILES)}")
    cfg = dict(PROFILES[profile])
    unknown = set(overrides) - set(cfg)
    if unknown:
        raise ConfigError(f"unknown setting(s) {sorted(unknown)}; known: {sorted(cfg)}")
    cfg.update({k: v for k, v in overrides.items() if v is not None})
    return cfg


def resolve(profile: str, **overrides) -> Settings:
    """The profile's :class:`~rlstm_utils.core.config.Settings`.

    >>> s = resolve("quick", repeats=3)
    >>> s.repeats, s.train.iters_per_traj, s.online.iters
    (3, 10, 5)
    """
    v = values(profile, **overrides)
    train = TrainConfig(v["epochs"], v["iters_per_traj"], v["lr"], v["window"], v["horizon"])
    online = OnlineConfig(v["online_iters"], v["lr"], v["window"], v["horizon"])
    return Settings(profile, train, online, v["repeats"], v["n_train"], v["n_test"], v["sim_trajectories"],
                    v["sim_extra_test"])


def from_parameters(profile: str, **params) -> Settings:
    """:func:`resolve` for notebook parameters, where 0 means "the profile's value".

    >>> from_parameters("paper", epochs=0, lr=0.0).train.epochs
    2
    """
    return resolve(profile, **{k: (None if v == 0 else v) for k, v in params.items()})
