import json

import numpy as np
import torch

from rlstm_utils import checkpoints, models, normalise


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
