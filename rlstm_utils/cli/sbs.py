"""``sbs``: write a trajectory CSV (the project's schema) as SBS-1 BaseStation text, for replay."""
from __future__ import annotations


def add_parser(sub):
    from ..surveillance import cli

    return cli.add_sbs_parser(sub)


def run(args) -> int:
    from ..surveillance import cli

    return cli.run_sbs(args)
