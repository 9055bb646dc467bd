"""``follow``: the data processing centre -- follow an SBS feed, predict every UAV, raise conflict alerts."""
from __future__ import annotations

LEARNED = ("mix", "lookahead", "lookahead-hindcast")


def add_parser(sub):
    from ..surveillance import cli

    p = cli.add_parser(sub)
    p.add_argument("--learned", nargs="?", const="mix", default=None, choices=LEARNED,
                   metavar="{mix,lookahead,lookahead-hindcast}",
                   help="also run one of this project's learned predictors on tracks with enough points (the motion "
                        "model covers the rest): 'mix' (the default when no name is given) is chapter 6's online "
                        "mixture, a residual network and the motion models weighted per track by their errors on its "
                        "reports; 'lookahead' is chapter 8's network for 10-120 s ahead, a residual over the IMM seen "
                        "through two minutes of history (tracks with fewer than 15 reports: --predictor); "
                        "'lookahead-hindcast' is that network used on a track only while its own prediction of the "
                        "track's latest report from 20 s before was no worse than --predictor's (docs/evidence.md). "
                        "They ship with the package (trained again on first use and cached if their training code "
                        "changed)")
    return p


def learned_predictor(name: str | None):
    """The learned predictor ``follow --learned name`` runs (None for none)."""
    if name is None:
        return None
    if name in ("lookahead", "lookahead-hindcast"):
        from ..encounters import lookahead_spread
        from ..predictors.hindcast import Hindcast

        net = lookahead_spread.load_default()            # the network with its own spread
        return net if name == "lookahead" else Hindcast(net)
    from ..studies.beyond import load_default_mixture
    from ..surveillance.mixture_adapter import MixtureAdapter

    return MixtureAdapter(load_default_mixture("at"))


def run(args) -> int:
    from ..surveillance import cli

    return cli.run(args, learned=learned_predictor(args.learned))
