"""Held-out families of the project's own generator: encounters whose parameters lie beyond every range that
training and validation drew from.

The look-ahead network, its spread, the tuned baselines and every operating point were fitted on encounters
of :class:`rlstm_utils.encounters.generator.EncounterModel` as it is by default. Each family here changes the
ADS-B side of the generator beyond those ranges -- nothing a detector saw in training or validation:

============ ==================================================== ===========================================
family       what changes                                          training and validation drew
============ ==================================================== ===========================================
``sparse``   mean report interval 5-8 s, 15-30 % of reports lost   1-5 s, 0-15 %
``noisy``    GNSS noise 4-8 m per axis, barometric noise 2-4 m      1.5-4 m, 0.5-2 m
============ ==================================================== ===========================================

Each family has its own frozen test seed (:data:`SEEDS`), apart from every seed of
:data:`rlstm_utils.encounters.generator.SEEDS`; :func:`problems` says where a family's ranges or seeds would
reach training or validation (``tests/test_evidence.py`` asserts there are none).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pandas as pd

from ..encounters import generator
from ..feeds import sbs

BASE = generator.EncounterModel()
FAMILIES = {
    "sparse": replace(BASE, interval_s=(5.0, 8.0), p_lost=(0.15, 0.30)),
    "noisy": replace(BASE, gnss_sigma_m=(4.0, 8.0), baro_sigma_m=(2.0, 4.0)),
}
SEEDS = {"sparse": 5001, "noisy": 5002}
SHIFTED = {"sparse": ("interval_s", "p_lost"), "noisy": ("gnss_sigma_m", "baro_sigma_m")}


def problems() -> list[str]:
    """Where a family overlaps training or validation: a shifted range that meets the default one (open at the
    shared end: 5 s is the default's top and the family's bottom), or a seed that training, validation or
    chapter 8's test uses."""
    out = []
    used = {s for seeds in generator.SEEDS.values() for s in seeds}
    for name, model in FAMILIES.items():
        for field in SHIFTED[name]:
            lo, hi = getattr(model, field)
            blo, bhi = getattr(BASE, field)
            if lo < bhi and hi > blo:
                out.append(f"{name}: {field} {lo}-{hi} overlaps the training range {blo}-{bhi}")
        if SEEDS[name] in used:
            out.append(f"{name}: seed {SEEDS[name]} is one of the generator's training, validation or test seeds")
    return out


def feeds(name: str, n: int, folder: Path) -> list[tuple[Path, pd.DataFrame]]:
    """Family ``name``'s test set: ``n`` encounters of its seed, its SBS file in ``folder`` and its truth."""
    df, truth = generator.draw(n, SEEDS[name], FAMILIES[name])
    path = Path(folder) / f"{name}_{SEEDS[name]}.sbs"
    sbs.write_sbs(df, path)
    return [(path, truth.assign(seed=SEEDS[name]))]


__all__ = ["FAMILIES", "SEEDS", "SHIFTED", "feeds", "problems"]
