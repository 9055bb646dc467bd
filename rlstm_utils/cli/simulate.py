"""``simulate``: write a uav-sim corpus as CSV."""
from __future__ import annotations

from pathlib import Path

from ..core.errors import ConfigError


def add_parser(sub):
    s = sub.add_parser("simulate", help=__doc__.split(": ", 1)[1])
    s.add_argument("--out", required=True, type=Path)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--n-trajectories", type=int, default=74)
    s.add_argument("--scenario", default="missions", choices=["missions", "encounters"],
                   help="missions: the uav-sim corpus; encounters: planned close encounters and near misses "
                        "(writes <out>_truth.csv beside --out)")
    s.add_argument("--sbs", type=Path, default=None, help="also write the reports as SBS text (for follow --replay)")
    return s


def run(args) -> int:
    from ..data import simulate

    if args.n_trajectories < 1:
        raise ConfigError(f"--n-trajectories must be >= 1, not {args.n_trajectories}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.scenario == "encounters":
        from ..encounters import scenario

        info = scenario.write(args.out, seed=args.seed, sbs_path=args.sbs)
        print(f"wrote the encounter scenario: {info}")
        return 0
    df = simulate.simulate(n_trajectories=args.n_trajectories, seed=args.seed)
    df.to_csv(args.out, index=False)
    if args.sbs is not None:
        from ..feeds import sbs

        sbs.write_sbs(df, args.sbs)
    print(f"wrote {len(df):,} reports of {df.traj_id.nunique()} trajectories to {args.out}")
    return 0
