"""``follow``: the data processing centre -- follow an SBS feed, predict every UAV, raise conflict alerts."""
from __future__ import annotations


def add_parser(sub):
    from ..surveillance import cli

    p = cli.add_parser(sub)
    p.add_argument("--learned", action="store_true",
                   help="also run this project's learned predictor (the online mixture of chapter 6: a residual "
                        "network and the motion models, weighted per track by their errors on its reports; trained "
                        "on first use and cached) on tracks with enough points; the motion model covers the rest")
    return p


def run(args) -> int:
    from ..surveillance import cli

    learned = None
    if args.learned:
        from ..studies.beyond import load_default_mixture
        from ..surveillance.mixture import MixtureAdapter

        learned = MixtureAdapter(load_default_mixture("at"))
    return cli.run(args, learned=learned)
