"""The screenshot of the operator's screen in the docs: chapter 7's encounter scenario replayed through ``follow
--web`` at a few times real time, the page in headless Chromium; at the first alert that stays open it is
selected (both predicted paths and their closest approach drawn) and the page saved.

    python benchmarks/screen_shot.py [--seed 7] [--speed 3] [--out docs/img/screen.png]
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import labpage  # noqa: E402  (the JupyterLab test's headless Chromium, loopback only)

TOKEN = "docs-screenshot-token-0001"
ROWS = "return Array.from(document.querySelectorAll('#open tr.alert')).map(r => r.dataset.id)"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--speed", type=float, default=3.0)
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--out", type=Path, default=Path("docs/img/screen.png"))
    args = p.parse_args()
    chromium, chromedriver = labpage.tools()
    work = Path(tempfile.mkdtemp())
    py = [sys.executable, "-m", "rlstm_utils"]
    subprocess.run([*py, "simulate", "--scenario", "encounters", "--seed", str(args.seed), "--out",
                    str(work / "enc.csv"), "--sbs", str(work / "enc.sbs")], check=True, capture_output=True)
    follow = subprocess.Popen([*py, "follow", "--replay", str(work / "enc.sbs"), "--speed", str(args.speed),
                               "--web", f"127.0.0.1:{args.port}", "--web-token", TOKEN, "--origin=36.0,120.0"],
                              stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    driver = labpage.browser(chromium, chromedriver, work / "profile", width=1400, height=820)
    try:
        for _ in range(100):
            try:
                driver.get(f"http://127.0.0.1:{args.port}/t/{TOKEN}/")
                break
            except Exception:
                time.sleep(0.2)
        seen = {}
        while follow.poll() is None:                     # an alert open for 3 s of wall time
            for ident in driver.execute_script(ROWS):
                seen.setdefault(ident, time.monotonic())
                if time.monotonic() - seen[ident] > 3.0:
                    driver.execute_script(f"document.querySelector('#open tr[data-id=\"{ident}\"]').click()")
                    time.sleep(1.5)
                    args.out.parent.mkdir(parents=True, exist_ok=True)
                    driver.save_screenshot(str(args.out))
                    print(f"saved {args.out} on alert {ident}")
                    return
            time.sleep(0.2)
        raise SystemExit("the replay ended before an alert stayed open for 3 s")
    finally:
        driver.quit()
        follow.terminate()
        follow.wait()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
