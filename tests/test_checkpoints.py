import json
import logging

import numpy as np
import pytest
import torch

from rlstm_utils.core import paths
from rlstm_utils.data import normalise
from rlstm_utils.learning import checkpoints, models
from rlstm_utils.learning.checkpoints import CheckpointError


def test_reload_gives_identical_predictions(tmp_path):
    frame = normalise.HistoryZScore(floor_m=7.0)
    m = models.build("bilstm", 3, seeds=[4, 5, 6], window=12)
    with torch.no_grad():
        m.flat.mul_(1.5)                                   # not the initial weights
    path = checkpoints.save(m, tmp_path / "bilstm", seeds=[4, 5, 6], scaler=frame, note="test")
    cfg = json.loads(path.with_suffix(".json").read_text())
    assert cfg["arch"] == "bilstm" and cfg["window"] == 12 and cfg["seeds"] == [4, 5, 6]
    assert cfg["scaler"]["kind"] == "history" and cfg["scaler"]["floor_m"] == 7.0
    back, cfg2 = checkpoints.load(tmp_path / "bilstm")
    X = np.random.default_rng(0).standard_normal((3, 20, 12, 3)).astype(np.float32)
    assert np.array_equal(models.predict(back, X), models.predict(m, X))
    assert normalise.from_dict(cfg2["scaler"]) == frame


def test_checkpoint_holds_no_code(tmp_path):
    path = checkpoints.save(models.build("lstm", 1), tmp_path / "lstm")
    state = torch.load(path, weights_only=True)              # refuses pickled code
    assert list(state) == ["flat"]


@pytest.fixture
def saved(tmp_path):
    return checkpoints.save(models.build("lstm", 2, seeds=[1, 2], window=12), tmp_path / "lstm", seeds=[1, 2],
                            scaler=normalise.ZScore((36.0, 120.0, 50.0), (0.1, 0.1, 20.0)))


def test_hash_is_recorded_and_checked(saved):
    cfg = json.loads(saved.with_suffix(".json").read_text())
    assert cfg["sha256"] == checkpoints.sha256(saved)
    raw = bytearray(saved.read_bytes())
    raw[-3000:-1000] = bytes(2000)                          # 2,000 overwritten bytes
    saved.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="content hash differs") as err:
        checkpoints.load(saved)
    assert str(saved) in str(err.value)


def test_old_checkpoint_without_hash_loads_with_a_warning(saved, caplog):
    js = saved.with_suffix(".json")
    cfg = json.loads(js.read_text())
    del cfg["sha256"]
    js.write_text(json.dumps(cfg))
    with caplog.at_level(logging.WARNING, logger="rlstm_utils.learning.checkpoints"):
        model, _ = checkpoints.load(saved)
    assert model.n_copies == 2 and "no content hash" in caplog.text


@pytest.mark.parametrize("edit, match", [
    (lambda c: c.update(hidden=c["hidden"] * 2), "shape"),
    (lambda c: c.pop("window"), "missing key"),
    (lambda c: c.update(n_copies=0), "positive integer"),
    (lambda c: c.update(arch="transformer"), "cannot build"),
    (lambda c: c["scaler"].update(std=[0.1, 0.0, 1.0]), "std must be"),
])
def test_config_mismatch_is_a_clean_error(saved, edit, match):
    js = saved.with_suffix(".json")
    cfg = json.loads(js.read_text())
    edit(cfg)
    js.write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match=match):
        checkpoints.load(saved)


@pytest.mark.parametrize("which", [".pt", ".json"])
def test_missing_or_truncated_files(saved, which):
    f = saved.with_suffix(which)
    f.write_bytes(f.read_bytes()[: len(f.read_bytes()) // 2])
    with pytest.raises(CheckpointError) as err:
        checkpoints.load(saved)
    assert saved.stem in str(err.value)
    f.unlink()
    with pytest.raises(CheckpointError, match="not found"):
        checkpoints.load(saved)


@pytest.mark.parametrize("scaler, ok", [
    ({"kind": "train", "mean": [1, 2, 3], "std": [1, 1, 1]}, True),
    ({"kind": "history", "floor_m": 5.0, "floor_alt_m": 2.0}, True),
    ({"kind": "train", "mean": [1, 2, 3], "std": [1, 1, float("nan")]}, False),
    ({"kind": "train", "mean": [1, 2], "std": [1, 1]}, False),
    ({"kind": "train", "mean": [1, 2, 3], "std": [1, -1, 1]}, False),
    ({"kind": "history", "floor_m": 0}, False),
    ({"kind": "other"}, False),
    ([1, 2, 3], False),
])
def test_validate_scaler(scaler, ok):
    if ok:
        assert checkpoints.validate_scaler(scaler) is scaler
    else:
        with pytest.raises(CheckpointError, match="scaler"):
            checkpoints.validate_scaler(scaler, file="scaler.json")


def test_load_scaler(tmp_path):
    p = tmp_path / "scaler.json"
    normalise.ZScore((36.0, 120.0, 50.0), (0.1, 0.1, 20.0)).save(p)
    assert checkpoints.load_scaler(p).std == (0.1, 0.1, 20.0)
    p.write_text('{"kind": "train", "mean": [1, 2, 3], "std": [0, 1, 1]}')
    with pytest.raises(CheckpointError, match="scaler.json"):
        checkpoints.load_scaler(p)
    p.write_text('{"kind": "train", "mean": [1, 2')
    with pytest.raises(CheckpointError, match="damaged JSON"):
        checkpoints.load_scaler(p)


def test_write_atomic_leaves_the_old_file_and_no_temporary_when_the_write_fails(tmp_path):
    target = tmp_path / "radii.json"
    target.write_text("old")

    def half_then_fail(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        paths.write_atomic(target, half_then_fail)
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["radii.json"]
    paths.write_atomic(target, lambda tmp: tmp.write_text("new"))
    assert target.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["radii.json"]
