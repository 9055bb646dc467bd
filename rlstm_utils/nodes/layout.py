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

from ..core import settings
from ..core.settings import setting
from ..core.validate import Rule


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


def _cuts_ok(text) -> bool:
    try:
        return isinstance(text, str) and _ints(text, "") is not None
    except ValueError:
        return False


_CUTS = "comma-separated cell numbers, none twice (e.g. 0 or -5,5)"


@dataclass(frozen=True)
class LayoutConfig:
    """How a deployment cuts the plane and sizes each node's halo: settings every member of it shares
    (``nodes``' options take their default, range and help from here, :mod:`rlstm_utils.core.settings`)."""

    cut_x: str = setting("", rule=Rule("str", _CUTS, pattern=r"[-+0-9, ]*"), option="--cut-x", metavar="COLS",
                         help="cell columns where a new block begins, e.g. 0 or -5,5 (cells as follow's sub_airspace)")
    cut_y: str = setting("", rule=Rule("str", _CUTS, pattern=r"[-+0-9, ]*"), option="--cut-y", metavar="ROWS",
                         help="cell rows where a new block begins")
    halo: int | None = setting(
        None, rule=Rule("int", "an integer number of cells >= 0 (left out: from --max-speed)", lo=0, special=(None,)),
        option="--halo", parse=int, metavar="CELLS",
        help="cells each node sees around its block (default: from --max-speed, the look-ahead and the prediction "
             "window, docs/scale.md)")
    max_speed: float = setting(40.0, rule=Rule("float", "a speed > 0 and <= 1,000 m/s", lo=0, lo_open=True, hi=1000),
                               option="--max-speed", help="largest UAV speed the halo is sized for, m/s")
    report_interval: float = setting(
        3.0, rule=Rule("float", "a number of seconds > 0 and <= 60", lo=0, lo_open=True, hi=60),
        option="--report-interval", help="longest interval between a UAV's reports the halo is sized for, seconds")
    halo_radius: float = setting(
        500.0, rule=Rule("float", "a number of metres >= 0 and <= 100,000", lo=0, hi=1e5), option="--halo-radius",
        help="allowance in the halo for the probe's error radius or 4 sigmas of its spread, metres")

    def __post_init__(self):
        settings.check(self)

    @staticmethod
    def cross_checks(values: dict, label) -> list[str]:
        return [f"{label(name)} must be {_CUTS}, not {values[name]!r}" for name in ("cut_x", "cut_y")
                if not _cuts_ok(values[name])]

    def layout(self, service, origin, window: int) -> Layout:
        """The blocks and halo of this layout for ``service`` (a
        :class:`~rlstm_utils.surveillance.service.ServiceConfig`) on the plane at ``origin`` whose predictions look
        at ``window`` reports: the halo as given, else :func:`halo_m`'s width in true metres (the plane's stretch
        at the distance beyond which reports warn widens it) in cells."""
        from ..surveillance.tracks import FAR_KM, Grid

        halo = self.halo
        if halo is None:
            width = halo_m(max(service.lookahead_s), service.max_age_s, window, self.report_interval, self.max_speed,
                           self.halo_radius, service.alerts.min_h_m)
            plane = Grid(service.tracks.grid_m, origin)
            far = FAR_KM * 1e3
            width *= max(float(plane.stretch(x, y)) for x, y in ((far, 0.0), (far, -far), (far, far)))
            halo = halo_cells(width, service.tracks.grid_m)
        return Layout.parse(self.cut_x, self.cut_y, halo)


__all__ = ["Layout", "LayoutConfig", "halo_cells", "halo_m"]
