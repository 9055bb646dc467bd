"""Predictors: one interface, one registry.

* :mod:`.registry` -- every predictor's name, label, colour, kind (defined once);
* :mod:`.base` -- the :class:`~.base.Predictor` protocol and the two formulations;
* :mod:`.kinematics`, :mod:`.imm` -- the motion models (constant velocity, constant acceleration, a
  Kalman filter; the IMM tracker with turns), and :mod:`.baselines` -- them by name, their settings files;
* :mod:`.motion` -- a motion model behind the predictor interface;
* :mod:`.networks` -- the paper's networks, frozen, and RLSTM online;
* :mod:`.residual`, :mod:`.mixture` -- chapter 6's residual network and online mixture.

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
