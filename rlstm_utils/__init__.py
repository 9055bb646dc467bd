"""rlstm_utils: the helper package behind the RLSTM notebooks.

Layers, each a folder; a module imports from its own layer or a lower one
(``docs/architecture.md``, checked by ``tests/test_layers.py``)::

    core         config, profiles, errors, validate, paths         (imported by all)
    data         sources, simulate, heldout, schema, cleaning, hints, split, normalise, windows, geo
    learning     models, fast, native + _kernels.c and _imm.c, training, online, checkpoints
    predictors   the Predictor interface and registry; motion models (kinematics, imm, baselines);
                 networks, residual, mixture
    studies      the chapters' protocols: evaluate, metrics, paper, beyond, readings, budget, user_data
    feeds        SBS text and the sources that carry it                (beside studies)
    report · surveillance · scale                                   (side by side)
    encounters   the scenarios and encounters the alerts are judged on, chapters 7-8's studies
    explore · nodes                                                 (side by side)
    cli          one module per command

A chapter imports what it needs, e.g.::

    from .data import sources, cleaning, split, normalise  # chapters 1-2
    from .learning import models, training, online  # chapters 3-4
    from .studies import evaluate, metrics  # chapters 3-5
    from .report import artefacts, plots  # every chapter
"""

__version__ = "0.1.0"
