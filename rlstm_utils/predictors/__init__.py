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
from .networks import FrozenNetwork, OnlineRLSTM

__all__ = ["FORMULATIONS", "FrozenNetwork", "MotionPredictor", "OnlineRLSTM", "Predictor", "registry"]
