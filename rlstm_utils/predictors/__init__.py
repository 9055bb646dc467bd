"""Predictors: one interface, one registry.

* :mod:`.registry` -- every predictor's name, label, colour, kind (defined once);
* :mod:`.base` -- the :class:`~.base.Predictor` protocol and the two formulations;
* :mod:`.motion` -- motion models (constant velocity, acceleration, Kalman);
* :mod:`.networks` -- the paper's networks, frozen, and RLSTM online.

Adding a predictor is one class with ``name``, ``fit`` and ``predict`` and one
:func:`~.registry.register` call (``docs/architecture.md``).
"""
from . import registry
from .base import FORMULATIONS, Predictor
from .motion import MotionPredictor


def __getattr__(name):
    """The networks import torch (~2 s): only when one is asked for, so a chapter that only plots or
    cleans data starts faster."""
    if name in ("FrozenNetwork", "OnlineRLSTM"):
        from . import networks

        return getattr(networks, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = ["FORMULATIONS", "FrozenNetwork", "MotionPredictor", "OnlineRLSTM", "Predictor", "registry"]
