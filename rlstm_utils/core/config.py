"""Configuration objects: frozen dataclasses that travel into checkpoints and the manifest.

:func:`rlstm_utils.core.profiles.resolve` builds a :class:`Settings` from a named
profile; its parts go to the code that needs them:

* :class:`TrainConfig` -- pretraining (Alg. 1, lines 2-7): :func:`rlstm_utils.learning.training.pretrain`;
* :class:`OnlineConfig` -- RLSTM's online loop (lines 8-17): :func:`rlstm_utils.learning.online.run`;
* :class:`EvalConfig` -- ``evaluate`` on a user's file: :func:`rlstm_utils.studies.user_data.evaluate_file`.

Every config checks its values when it is made (:class:`~rlstm_utils.core.errors.ConfigError`
naming the setting), so a bad value never reaches the training loop.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from .errors import ConfigError

ARCHS = ("mlp", "rnn", "lstm", "bilstm")      # the paper's networks (rlstm_utils.learning.models builds them)


def _check_positive(obj, *names) -> None:
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise ConfigError(f"{type(obj).__name__}.{name} must be > 0, not {value!r}")


class _Config:
    def to_dict(self) -> dict:
        """Plain JSON-ready values (what checkpoints and the manifest store)."""
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict):
        """The config from :meth:`to_dict` output; unknown keys are ignored (older files)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


@dataclass(frozen=True)
class TrainConfig(_Config):
    epochs: int = 2             # e
    iters_per_traj: int = 300   # k
    lr: float = 0.01            # Adam learning rate
    window: int = 15
    horizon: int = 2
    order: str = "blocks"       # blocks: k iterations per trajectory in a row (Alg. 1); shuffled: windows mixed
    clip: float = 0.0           # > 0: guards on (gradient-norm clip, reset of a diverged copy); 0: the paper

    def __post_init__(self):
        _check_positive(self, "epochs", "iters_per_traj", "lr", "window", "horizon")
        if self.order not in ("blocks", "shuffled"):
            raise ConfigError(f"TrainConfig.order must be 'blocks' or 'shuffled', not {self.order!r}")


@dataclass(frozen=True)
class OnlineConfig(_Config):
    iters: int = 300       # k: Adam iterations per received point
    lr: float = 0.01
    window: int = 15
    horizon: int = 2
    carry: bool = True     # keep weights (and Adam state) between steps, as the paper does
    clip: float = 0.0      # > 0: guards on (gradient-norm clip, reset of a diverged copy); 0: the paper
    # fewer iterations (both off by default: the paper's fixed k); see rlstm_utils.learning.online.run
    stop_patience: int = 0     # > 0: train in chunks of this many iterations, stop when a chunk's mean loss
    stop_tol: float = 0.01     #      is not below the best chunk's by this fraction (early stopping)
    skip_radius: float = 0.0   # > 0: no retraining when the new point was predicted this close (normalised units)

    def __post_init__(self):
        _check_positive(self, "iters", "lr", "window", "horizon")
        if self.stop_patience < 0 or self.stop_tol < 0 or self.skip_radius < 0:
            raise ConfigError("OnlineConfig.stop_patience, stop_tol and skip_radius must be >= 0")


@dataclass(frozen=True)
class Settings(_Config):
    """One profile's settings: the protocol of a whole report run."""

    profile: str
    train: TrainConfig
    online: OnlineConfig
    repeats: int = 10           # independent seeds, pretraining included
    n_train: int = 67           # training trajectories
    n_test: int = 7             # the paper's test trajectories T1..T7
    sim_trajectories: int = 74  # uav-sim corpus size
    sim_extra_test: int = 0     # uav-sim missions beyond the corpus, held out: extended test set only

    def __post_init__(self):
        _check_positive(self, "repeats", "n_train", "n_test", "sim_trajectories")
        if self.sim_extra_test < 0:
            raise ConfigError("Settings.sim_extra_test must be >= 0")

    @property
    def window(self) -> int:
        return self.train.window

    @property
    def horizon(self) -> int:
        return self.train.horizon

    @property
    def lr(self) -> float:
        return self.train.lr


@dataclass(frozen=True)
class EvalConfig(_Config):
    """What ``evaluate`` runs on a user's file, and how the file is read."""

    columns: dict = field(default_factory=dict)   # file column -> schema column
    time_unit: str = "s"                          # s, ms, us, ns or datetime
    alt_unit: str = "m"                           # m or ft
    models: tuple = ()                            # registry names; () = every default predictor
    checkpoint: Path | None = None                # a paper checkpoint; None = no paper networks
    online_iters: int = 300                       # RLSTM's k
    repeats: int | None = None                    # pretrained copies to use; None = all
    thin_every: int = 1                           # keep every n-th report
    formulation: str = "next"                     # next (times unknown, the paper's) or at (times given)

    def __post_init__(self):
        if self.formulation not in ("next", "at"):
            raise ConfigError(f"formulation must be next or at, not {self.formulation!r}")
        if self.time_unit not in ("s", "ms", "us", "ns", "datetime"):
            raise ConfigError(f"time_unit must be s, ms, us, ns or datetime, not {self.time_unit!r}")
        if self.alt_unit not in ("m", "ft"):
            raise ConfigError(f"alt_unit must be m or ft, not {self.alt_unit!r}")
        _check_positive(self, "online_iters", "thin_every")
        if self.repeats is not None and self.repeats < 1:
            raise ConfigError(f"repeats must be >= 1, not {self.repeats!r}")


@dataclass(frozen=True)
class BeyondConfig(_Config):
    """The residual predictor of chapter 6: what is tried on validation, and how it trains."""

    motion: tuple = ("cv", "kf", "imm")   # motion models scored beside it
    priors: tuple = ("kf", "imm")     # motion models tried as the prior (chosen on validation)
    n_features: int = 4               # 3: positions; 4: and the report times; 7: and velocities
    epochs: int = 4                   # pretraining passes (windows shuffled across trajectories)
    iters_per_traj: int = 300
    lr: float = 0.01
    online_iters: tuple = (0, 20)     # k per received point tried on validation; 0 = frozen
    online_lr: float = 0.001
    mix_forget: tuple = (0.8, 0.95)   # online mixture: discount per step, tried on validation
    mix_power: tuple = (1.0, 4.0)     # ... weight exponent (large: follow the leader), tried on validation
    mix_pseudo: float = 5.0           # ... weight of the validation errors, in reports
    clip: float = 1.0                 # guards: gradient-norm clip and reset of diverged copies
    repeats: int = 5
    val_fraction: float = 0.25        # training flights held out for validation
    seed: int = 0

    def __post_init__(self):
        _check_positive(self, "n_features", "epochs", "iters_per_traj", "lr", "online_lr", "clip", "repeats",
                        "mix_pseudo")
        if not all(0 < f <= 1 for f in self.mix_forget) or not all(p > 0 for p in self.mix_power):
            raise ConfigError(f"BeyondConfig.mix_forget must lie in (0, 1] and mix_power be > 0, not "
                              f"{self.mix_forget}, {self.mix_power}")
        if self.n_features not in (3, 4, 7):
            raise ConfigError(f"BeyondConfig.n_features must be 3, 4 or 7, not {self.n_features}")
        if not 0 < self.val_fraction < 1:
            raise ConfigError(f"BeyondConfig.val_fraction must be in (0, 1), not {self.val_fraction}")
        if any(k < 0 for k in self.online_iters):
            raise ConfigError(f"BeyondConfig.online_iters must be >= 0, not {self.online_iters}")
