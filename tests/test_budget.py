"""Iteration budgets (rlstm_utils.studies.budget): accuracy against iterations spent, chapter 4 section 4.5."""
import numpy as np
import pytest

from rlstm_utils.data import normalise, simulate
from rlstm_utils.learning import models, online, training
from rlstm_utils.report import plots
from rlstm_utils.studies import budget


@pytest.fixture(scope="module")
def tiny():
    df = simulate.simulate(8, seed=3)
    ids = list(dict.fromkeys(df.traj_id))
    train, test = df[df.traj_id.isin(ids[:5])], df[df.traj_id.isin(ids[5:])]
    frame = normalise.ZScore.fit(train)
    arrays = lambda d: [frame.windows(g[["lat", "lon", "alt"]].to_numpy(), 15, 2)  # noqa: E731
                        for _, g in d.groupby("traj_id", sort=False)]
    model = models.build("lstm", 2, seeds=[0, 1])
    training.pretrain(model, [frame.transform(g[["lat", "lon", "alt"]].to_numpy()).astype(np.float32)
                              for _, g in train.groupby("traj_id")],
                      [0, 1], training.TrainConfig(epochs=1, iters_per_traj=10), progress=False)
    return model, frame, arrays(train), arrays(test), list(dict.fromkeys(test.traj_id)), test


def test_iterations_table_one_row_per_variant_and_iterations_spent(tiny):
    model, frame, train_arrays, test_arrays, test_ids, test = tiny
    radius = budget.skip_radius_from_training(model, train_arrays)
    assert radius > 0
    same, metres = budget.skip_radius_from_training(model, train_arrays, metres=True)
    assert same == radius and metres > 0
    named = budget.default_variants(online.OnlineConfig(iters=12), [radius], [metres])
    assert list(named)[-1] == f"skip ~{metres:.0f} m (r={radius:.3g})"
    k = 12
    variants = budget.default_variants(online.OnlineConfig(iters=k), [radius])
    assert list(variants) == ["k=12 (chapter 4)", "k=4", "k=1", "stop p=1", "stop p=2", f"skip r={radius:.3g}"]
    table = budget.iterations_table(model, test_arrays, test_ids, test, frame, [0, 1], variants, repeats=2)
    assert table.variant.tolist() == list(variants)
    fixed = table[(table.stop_patience == 0) & (table.skip_radius == 0)]
    assert (fixed.iters_per_report == fixed.iters).all()
    assert (fixed.min_iters_per_report == fixed.iters).all() and (fixed.max_iters_per_report == fixed.iters).all()
    adaptive = table[(table.stop_patience > 0) | (table.skip_radius > 0)]
    assert (adaptive.max_iters_per_report <= k).all() and (adaptive.iters_per_report > 0).all()
    assert (table.repeats == 2).all() and np.isfinite(table[["mean_m", "std_m"]].to_numpy()).all()
    assert (table.uavs_realtime > 0).all()
    fig = plots.iterations(table)
    assert fig.axes[0].get_xscale() == "log"
