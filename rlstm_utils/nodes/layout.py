"""Blocks of cells and their halo: which node owns a cell, which nodes must see its reports.

The plane's grid of ``grid_m`` cells (:class:`rlstm_utils.surveillance.tracks.Grid`, cell ids
``"column,row"``) is cut at cell columns ``cuts_x`` and rows ``cuts_y`` into blocks named
``"bx-by"`` (``bx`` counts the column cuts at or left of a cell); the outer blocks reach to infinity,
so every cell has one owner. A node sees its block and ``halo`` cells around it.

The halo (docs/scale.md): a node must follow every UAV that can be in a pair whose midpoint lies in
its block, with the whole history its prediction looks at. Such a UAV is within
``v_max (T + t_age) + r + min_h / 2`` of the midpoint (``T`` the probe's look-ahead, ``t_age`` the
oldest prediction still probed, ``r`` the largest error radius), and its window reaches back
``window x report interval`` seconds, ``v_max`` times that in metres.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from functools import lru_cache


def halo_m(lookahead_s: float, max_age_s: float, window: int, report_s: float, v_max: float,
           radius_m: float = 0.0, min_h_m: float = 50.0) -> float:
    """Halo width in metres: ``v_max (lookahead_s + max_age_s + window report_s) + radius_m + min_h_m / 2``.

    >>> round(halo_m(30.0, 10.0, 15, 3.0, 40.0))
    3425
    """
    if not v_max > 0:
        raise ValueError(f"the largest speed tracked must be positive, not {v_max}")
    return v_max * (lookahead_s + max_age_s + window * report_s) + radius_m + min_h_m / 2


def _ints(text: str, what: str) -> tuple[int, ...]:
    try:
        values = tuple(sorted(int(v) for v in text.split(",") if v.strip()))
    except ValueError:
        raise ValueError(f"{what}: expected comma-separated cell numbers, not {text!r}") from None
    if len(set(values)) != len(values):
        raise ValueError(f"{what}: a cut given twice in {text!r}")
    return values


@dataclass(frozen=True)
class Layout:
    """Blocks cut at cell columns ``cuts_x`` and rows ``cuts_y``; each node sees ``halo`` cells around its block."""
    cuts_x: tuple = ()
    cuts_y: tuple = ()
    halo: int = 0

    @classmethod
    def parse(cls, cuts_x: str = "", cuts_y: str = "", halo: int = 0) -> Layout:
        if halo < 0:
            raise ValueError(f"the halo is a number of cells >= 0, not {halo}")
        return cls(_ints(cuts_x, "--cut-x"), _ints(cuts_y, "--cut-y"), int(halo))

    def blocks(self) -> list[str]:
        return [f"{bx}-{by}" for bx in range(len(self.cuts_x) + 1) for by in range(len(self.cuts_y) + 1)]

    def check(self, block: str) -> str:
        if block not in self.blocks():
            raise ValueError(f"no block {block!r} in this layout: choose from {', '.join(self.blocks())}")
        return block

    def block_of(self, cell: str) -> str:
        i, j = (int(v) for v in cell.split(","))
        return f"{bisect_right(self.cuts_x, i)}-{bisect_right(self.cuts_y, j)}"

    def viewers(self, cell: str) -> tuple[str, ...]:
        """The blocks whose block-plus-halo holds ``cell``."""
        return _viewers(self, cell)


@lru_cache(maxsize=65536)
def _viewers(layout: Layout, cell: str) -> tuple[str, ...]:
    i, j = (int(v) for v in cell.split(","))
    h = layout.halo
    xs = range(bisect_right(layout.cuts_x, i - h), bisect_right(layout.cuts_x, i + h) + 1)
    ys = range(bisect_right(layout.cuts_y, j - h), bisect_right(layout.cuts_y, j + h) + 1)
    return tuple(f"{bx}-{by}" for bx in xs for by in ys)


def halo_cells(width_m: float, grid_m: float) -> int:
    """Cells of ``grid_m`` that cover ``width_m``."""
    return max(0, math.ceil(width_m / grid_m - 1e-9))


__all__ = ["Layout", "halo_cells", "halo_m"]
