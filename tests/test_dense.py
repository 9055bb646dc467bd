"""Dense traffic stays within memory: the probe finds and evaluates its candidate pairs a bounded chunk at a
time, and the alerts are those of one pass over all of them (a chunk of 3 pairs forced here)."""
import nodefeed
import numpy as np
import pytest

from rlstm_utils.surveillance import service as service_module


@pytest.mark.parametrize("whole", [10**9, 5])          # candidates found in one call, or a block at a time
@pytest.mark.parametrize("probe", ["probability", "radius"])
def test_a_small_pair_chunk_raises_the_alerts_of_one_pass(probe, whole):
    s = nodefeed.service(probe)
    s.pair_chunk, s.pairs_whole = 3, whole
    for rec in nodefeed.records():
        s.step(rec)
    s.finish()
    assert s.stats["probed_pairs"] > 100                           # many chunks were probed
    assert nodefeed.canon(list(s.alerts.written)) == nodefeed.canon(nodefeed.single(probe))


def test_chunks_join_to_one_call():
    pairs = np.arange(20).reshape(10, 2)
    out = service_module._in_chunks(lambda pc: {"a": pc[:, 0] * 2, "b": pc.sum(1)}, pairs, 3)
    assert out["a"].tolist() == (pairs[:, 0] * 2).tolist() and out["b"].tolist() == pairs.sum(1).tolist()
    empty = service_module._in_chunks(lambda pc: {"a": pc[:, 0]}, pairs[:0], 3)
    assert empty["a"].shape == (0,)


def test_candidates_a_block_at_a_time_are_the_candidates_of_one_call():
    from rlstm_utils.surveillance.conflicts import candidate_chunks, candidate_pairs

    rng = np.random.default_rng(1)
    xy, reach = rng.uniform(0, 1000, (300, 2)), rng.uniform(20, 120, 300)
    one = {tuple(p) for p in candidate_pairs(xy, reach).tolist()}
    parts = list(candidate_chunks(xy, reach, chunk=500, whole=10))
    assert len(parts) > 10 and all(len(p) <= 500 for p in parts)
    got = [tuple(p) for part in parts for p in part.tolist()]
    assert len(got) == len(set(got)) and set(got) == one
