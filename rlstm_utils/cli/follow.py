"""``follow``: the data processing centre -- follow an SBS feed, predict every UAV, raise conflict alerts."""
from __future__ import annotations


def add_parser(sub):
    from ..surveillance import cli

    return cli.add_parser(sub)


def run(args) -> int:
    from ..surveillance import cli

    return cli.run(args, learned=None)
