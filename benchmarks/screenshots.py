"""The four explore widgets as they look in JupyterLab: one picture each in docs/img/ (explore_*.png).

Runs a notebook with one cell per widget in the project's JupyterLab, in headless Chromium, as
``tests/test_lab_browser.py`` does (``tests/labpage.py``; needs chromium, chromium-driver and selenium),
photographs each cell's output and writes it trimmed of its white margin, as a 256-colour PNG.
``explore.online`` gets a small LSTM pretrained here on simulated flights (a few seconds, native kernels).

    python benchmarks/screenshots.py [--out docs/img] [--width 1200]
"""
from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import labpage  # noqa: E402

CELLS = {
    "trajectory": """from rlstm_utils import explore
from rlstm_utils.data import simulate

flights = simulate.simulate(n_trajectories=3, seed=3)
explore.trajectory(flights, step=24)""",
    "online": """from rlstm_utils.core.config import OnlineConfig, TrainConfig
from rlstm_utils.data.normalise import HistoryZScore
from rlstm_utils.learning import models, training

frame = HistoryZScore()
train = simulate.simulate(n_trajectories=8, seed=1)
pretrained = models.build("lstm", 1, seeds=[0])
training.pretrain(pretrained, [frame.windows(g[["lat", "lon", "alt"]].to_numpy()) for _, g in train.groupby("traj_id")],
                  [0], TrainConfig(epochs=1, iters_per_traj=100), progress=False)
explore.online(pretrained, flights[flights.traj_id == flights.traj_id.iloc[0]], frame,
               cfg=OnlineConfig(iters=50), step=20)""",
    "replay": "explore.replay(seed=7, step=200)",
    "frames": "explore.frames()",
}


def trimmed_png(png: bytes, width: int) -> bytes:
    """``png`` without its white margin (8 px kept), at most ``width`` wide, as an optimised 256-colour PNG."""
    from PIL import Image, ImageChops

    img = Image.open(io.BytesIO(png)).convert("RGB")
    box = ImageChops.difference(img, Image.new("RGB", img.size, "white")).getbbox() or (0, 0, *img.size)
    pad = 8
    img = img.crop((max(box[0] - pad, 0), max(box[1] - pad, 0), min(box[2] + pad, img.width),
                    min(box[3] + pad, img.height)))
    if img.width > width:
        img = img.resize((width, round(img.height * width / img.width)), Image.LANCZOS)
    out = io.BytesIO()
    img.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(out, "PNG", optimize=True)
    return out.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img")
    ap.add_argument("--width", type=int, default=1200, help="the widest a picture may be (px)")
    args = ap.parse_args(argv)
    found = labpage.tools()
    if isinstance(found, str):
        sys.exit(found)
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        (scratch / "root").mkdir()
        labpage.notebook(scratch / "root" / "widgets.ipynb", *CELLS.values())
        lab, driver = labpage.Lab(scratch / "root", scratch), None
        try:
            driver = labpage.browser(*found, scratch / "profile", width=args.width + 140, height=5200)
            lab.wait()
            lab.open_session("widgets.ipynb")
            labpage.run_all(driver, lab, "widgets.ipynb", outputs=len(CELLS), timeout=300)
            ActionChains(driver).move_to_element(driver.find_element(By.CSS_SELECTOR, ".jp-Toolbar")).perform()
            time.sleep(1.0)                                   # no hover tooltip; the last relayouts
            args.out.mkdir(parents=True, exist_ok=True)
            cells = driver.find_elements(By.CSS_SELECTOR, ".jp-Notebook .jp-CodeCell")
            for name, cell in zip(CELLS, cells):
                shot = cell.find_element(By.CSS_SELECTOR, ".jp-OutputArea-output")
                driver.execute_script("arguments[0].scrollIntoView()", shot)
                png = trimmed_png(shot.screenshot_as_png, args.width)
                path = args.out / f"explore_{name}.png"
                path.write_bytes(png)
                print(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: {len(png) / 1e3:.0f} kB")
        finally:
            if driver is not None:
                driver.quit()
            lab.close()
    print(f"{time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
