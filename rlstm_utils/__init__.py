"""rlstm_utils: the helper package behind the RLSTM notebooks.

One module per concept -- import what a chapter needs::

    from rlstm_utils import sources, cleaning, split, normalise   # chapters 1-2
    from rlstm_utils import models, training, baselines, metrics  # chapter 3
    from rlstm_utils import online                                # chapter 4
    from rlstm_utils import plots, report                         # chapter 5 and the report

Data flow: sources -> cleaning -> split -> normalise -> windows -> models /
baselines -> evaluate -> metrics -> plots. Paths come from :mod:`paths`;
artefacts passed between notebooks from :mod:`artefacts`.
"""

__version__ = "0.1.0"
