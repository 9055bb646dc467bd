"""The operator's screen under load: does an open page slow the service, and how fast does the page redraw?

N UAVs reporting every 2 s (``scenario_study.traffic``, chapter 7's throughput load) go through the service as fast
as possible, the Kalman filter and the probability probe, twice in one run: alone, then with ``follow --web``'s
screen serving a page open in headless Chromium. The service is pinned to core 0, the browser and the screen's
page server (a process of its own) to core 1 (``taskset``, ``sched_setaffinity``), as an operator's machine would
run them side by side. Reported: feed seconds per wall second
alone (before and after) and with the page, and the slowdown against the mean alone; the page's snapshots received
and its redraw time (``window.__screen.lastDrawMs``, the Performance API, sampled every 0.5 s); the bytes of one
snapshot.

    python benchmarks/screen_load.py [--uavs 2000] [--feed-s 60] [--screenshot docs/screen.png]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import threading
import time
from pathlib import Path

import numpy as np

from rlstm_utils.encounters.scenario_study import traffic
from rlstm_utils.feeds import sbs
from rlstm_utils.screen import Screen, ScreenConfig
from rlstm_utils.surveillance import calibration, predict
from rlstm_utils.surveillance.service import Service, ServiceConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import labpage  # noqa: E402  (the JupyterLab test's headless Chromium, loopback only)

STATE = "return [window.__screen.snapshots, window.__screen.lastDrawMs]"


def _service(motion, spread):
    return Service(ServiceConfig(status_every_s=0, probe="probability"), motion=motion, spread=spread)


def run(lines, motion, spread, screen=None) -> float:
    service = _service(motion, spread)
    observe = None if screen is None else screen.observe
    t0 = time.perf_counter()
    service.run(iter(lines), observe=observe)
    return time.perf_counter() - t0, service


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uavs", type=int, default=2000)
    p.add_argument("--feed-s", type=float, default=60.0)
    p.add_argument("--screenshot", type=Path, default=None, help="save the page as PNG at the end")
    args = p.parse_args()
    os.sched_setaffinity(0, {0})
    motion = predict.motion("kf")
    spread = {motion.name: calibration.spread_for(motion)}
    lines = list(sbs.to_sbs(traffic(args.uavs, args.feed_s), callsign_every=10))
    alone, _ = run(lines, motion, spread)

    found = labpage.tools()
    if isinstance(found, str):
        raise SystemExit(found)
    chromium, chromedriver = found
    pinned = Path("/tmp/screen_load_driver")
    pinned.write_text(f"#!/bin/sh\nexec taskset -c 1 {chromedriver} \"$@\"\n")
    pinned.chmod(0o755)
    screen = Screen(ScreenConfig(web="127.0.0.1:0")).start()
    os.sched_setaffinity(screen.pid, {1})                # the page server beside the browser
    profile = Path("/tmp/screen_load_profile")
    shutil.rmtree(profile, ignore_errors=True)
    driver = labpage.browser(chromium, str(pinned), profile, width=1400, height=900)
    draws, stop = [], threading.Event()
    try:
        driver.get(screen.url)
        labpage.wait_for(driver, "return window.__screen !== undefined", 30, "the page")

        def sample():
            while not stop.is_set():
                try:
                    draws.append(driver.execute_script(STATE))
                except Exception:
                    pass
                time.sleep(0.5)
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        served, service = run(lines, motion, spread, screen)
        screen.flush(service)
        time.sleep(2.0)
        stop.set()
        sampler.join(5)
        if args.screenshot is not None:
            driver.save_screenshot(str(args.screenshot))
    finally:
        driver.quit()
        screen.close()
    after, _ = run(lines, motion, spread)               # alone again: the machine's drift between the runs
    size = len(screen.latest.get("text", ""))
    ms = np.array([d[1] for d in draws if d and d[0] > 0], float)
    out = {"uavs": args.uavs, "feed_s": args.feed_s, "reports": service.stats["reports"],
           "realtime_alone": [round(args.feed_s / alone, 2), round(args.feed_s / after, 2)],
           "realtime_with_page": round(args.feed_s / served, 2),
           "slowdown": round(served / (0.5 * (alone + after)) - 1.0, 3),
           "snapshots_received": int(max((d[0] for d in draws), default=0)),
           "snapshot_bytes": size, "redraw_ms_p50": round(float(np.median(ms)), 1) if len(ms) else None,
           "redraw_ms_max": round(float(ms.max()), 1) if len(ms) else None, "screen": dict(screen.events)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
