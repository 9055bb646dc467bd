"""``simulate``: write a uav-sim corpus as CSV."""
from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError


def add_parser(sub):
    s = sub.add_parser("simulate", help=__doc__.split(": ", 1)[1])
    s.add_argument("--out", required=True, type=Path)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--n-trajectories", type=int, default=74)
    return s


def run(args) -> int:
    from .. import simulate

    if args.n_trajectories < 1:
        raise ConfigError(f"--n-trajectories must be >= 1, not {args.n_trajectories}")
    df = simulate.simulate(n_trajectories=args.n_trajectories, seed=args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(args.out, index=False)
    print(f"wrote {len(df):,} reports of {df.traj_id.nunique()} trajectories to {args.out}")
    return 0
