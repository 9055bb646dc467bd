"""``follow`` behind a real ADS-B receiver: recorded Mode S frames played into dump1090 as Beast binary.

The frames are a whole recorded flight (``traffic``'s sample ``rs1090/full_flight_short.jsonl``: an airliner,
ICAO 393322, Paris CDG to Toulouse, 80 min, 57,793 raw frames with their receive times). They are sent,
Beast-framed (0x1a, type '2'/'3', the 6-byte 12 MHz timestamp, a signal byte, the frame; every 0x1a
doubled), to ``dump1090-mutability --net-only``'s Beast input, paced at ``--speed`` times their own spacing;
``follow --sbs`` reads dump1090's SBS output, and a second connection records that output (``--record``).
Reported: what dump1090 wrote (lines by message type, altitudes, how its stamps relate to the frames'
times) and ``follow``'s summary (reports, tracks, skipped by rule, track events).

dump1090 stamps each SBS line with the time *it* read the frame, in the receiver's local time zone
(``localtime_r``): a replay faster than real time compresses the flight (the aircraft looks ``--speed``
times as fast), and a receiver whose ``TZ`` is not UTC stamps hours off UTC (``--tz`` sets dump1090's).

    apt-get install -y dump1090-mutability
    python benchmarks/receiver_replay.py [--start-min 0] [--minutes 20] [--speed 1] [--tz UTC]
        [--record out.sbs] [--follow-arg=--origin=49.0,2.5]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

from rlstm_utils.feeds import sbs

SAMPLE = "rs1090/full_flight_short.jsonl"
TICKS = 12e6                       # Beast timestamps count a 12 MHz clock


def samples() -> Path:
    import traffic.data.samples as s
    return Path(s.__file__).parent


def beast(frame: bytes, ticks: int, signal_level: int = 0x80) -> bytes:
    """One Beast binary record (type '2' for 7-byte frames, '3' for 14-byte ones), 0x1a doubled in the body.

    >>> beast(bytes.fromhex("5d3981e46dc8eb"), 0x1a).hex()
    '1a3200000000001a1a805d3981e46dc8eb'
    """
    kind = {7: b"2", 14: b"3"}[len(frame)]
    body = (ticks % (1 << 48)).to_bytes(6, "big") + bytes([signal_level]) + frame
    return b"\x1a" + kind + body.replace(b"\x1a", b"\x1a\x1a")


def frames(path: Path, start_min: float, minutes: float) -> list[tuple[float, bytes]]:
    """(receive time, frame) of the recorded frames from ``start_min`` for ``minutes`` of their own time."""
    out = []
    with open(path) as f:
        for line in f:
            d = json.loads(line)
            out.append((float(d["timestamp"]), bytes.fromhex(d["frame"])))
    t0 = out[0][0] + 60 * start_min
    return [(t, b) for t, b in out if t0 <= t < t0 + 60 * minutes]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def connect(port: int, timeout: float = 10.0) -> socket.socket:
    end = time.monotonic() + timeout
    while True:
        try:
            return socket.create_connection(("127.0.0.1", port), timeout=5)
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.1)


def record(sock: socket.socket, out, stop: threading.Event) -> None:
    sock.settimeout(0.5)
    while not stop.is_set():
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        except OSError:
            return
        if not data:
            return
        out.write(data)


def echo(stream, connected: threading.Event) -> None:
    """Pass follow's log on to stderr; ``connected`` once it has connected to the SBS port."""
    for line in stream:
        sys.stderr.write(line)
        if "connected to" in line:
            connected.set()


def play(port: int, recorded: list[tuple[float, bytes]], speed: float) -> float:
    """Send the frames paced at ``speed`` x their own spacing; the wall time the first one went."""
    t_first = recorded[0][0]
    with connect(port) as s:
        start = time.monotonic()
        for t, frame in recorded:
            wait = start + (t - t_first) / speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            s.sendall(beast(frame, round((t - t_first) * TICKS)))
        return time.time() - (time.monotonic() - start)


def describe(path: Path, recorded, sent_wall: float, speed: float) -> dict:
    """What dump1090 wrote: lines by SBS type, position altitudes (ft), and its stamps against the frames'."""
    kinds, alts, stamps = Counter(), [], []
    parser = sbs.Parser()
    for raw in path.read_bytes().splitlines():
        f = raw.decode("ascii", "replace").split(",")
        if len(f) > 1 and f[0] == "MSG":
            kinds[f"MSG,{f[1]}"] += 1
            if f[1] == "3" and f[11]:
                alts.append(int(f[11].rstrip("H")))
        rec = parser.line(raw)
        if rec is not None:
            stamps.append(rec.t)
    flight_s = recorded[-1][0] - recorded[0][0]
    return {"sbs_lines": dict(sorted(kinds.items())), "parse_skipped": dict(parser.counts),
            "altitude_ft": [min(alts), max(alts)] if alts else None,
            "frames_span_s": round(flight_s, 1),
            "stamps_span_s": round(max(stamps) - min(stamps), 1) if stamps else None,
            "first_stamp_minus_send_wall_s": round(min(stamps) - sent_wall, 1) if stamps else None}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=Path, default=None, help=f"JSON lines with timestamp and frame (default: "
                                                              f"traffic's {SAMPLE})")
    p.add_argument("--start-min", type=float, default=0.0, help="minutes into the recording to start")
    p.add_argument("--minutes", type=float, default=20.0, help="minutes of the recording to play")
    p.add_argument("--speed", type=float, default=1.0, help="times real time")
    p.add_argument("--tz", default="UTC", help="dump1090's TZ (it stamps SBS in local time)")
    p.add_argument("--record", type=Path, default=None, help="keep dump1090's SBS output here")
    p.add_argument("--dump1090", default="dump1090-mutability")
    p.add_argument("--follow-arg", action="append", default=[], help="one more argument for follow")
    p.add_argument("--beast", action="store_true", help="also run a second follow on dump1090's Beast output "
                                                         "(--beast), beside the one on its SBS output")
    a = p.parse_args()
    exe = shutil.which(a.dump1090)
    if exe is None:
        sys.exit(f"{a.dump1090} not found: apt-get install -y dump1090-mutability")
    recorded = frames(a.frames or samples() / SAMPLE, a.start_min, a.minutes)
    work = Path(tempfile.mkdtemp(prefix="receiver_"))
    bi, sbs_port, bo = free_port(), free_port(), free_port()
    d1090 = subprocess.Popen([exe, "--net-only", "--net-bind-address", "127.0.0.1", "--net-bi-port", str(bi),
                              "--net-sbs-port", str(sbs_port), "--net-ri-port", "0", "--net-ro-port", "0",
                              "--net-bo-port", str(bo if a.beast else 0), "--net-http-port", "0", "--quiet"],
                             env={**os.environ, "TZ": a.tz}, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        tap = connect(sbs_port)
        sbs_file = a.record or work / "dump1090.sbs"
        stop = threading.Event()
        with open(sbs_file, "wb") as out:
            rec = threading.Thread(target=record, args=(tap, out, stop), daemon=True)
            rec.start()
            status = work / "status.json"
            follow = subprocess.Popen([sys.executable, "-m", "rlstm_utils", "follow", "--sbs", f"127.0.0.1:{sbs_port}",
                                       "--alerts", str(work / "alerts.jsonl"), "--status", str(status),
                                       "--status-every", "0", "--idle-timeout", "600", *a.follow_arg],
                                      stderr=subprocess.PIPE, text=True)
            connected = threading.Event()
            threading.Thread(target=echo, args=(follow.stderr, connected), daemon=True).start()
            runs = [(follow, status)]
            if a.beast:                        # the same frames, from dump1090's Beast output, decoded by follow
                b_status = work / "status_beast.json"
                b_follow = subprocess.Popen([sys.executable, "-m", "rlstm_utils", "follow", "--beast",
                                             f"127.0.0.1:{bo}", "--status", str(b_status), "--status-every", "0",
                                             "--idle-timeout", "600", *a.follow_arg], stderr=subprocess.PIPE, text=True)
                b_connected = threading.Event()
                threading.Thread(target=echo, args=(b_follow.stderr, b_connected), daemon=True).start()
                if not b_connected.wait(300):
                    sys.exit("follow --beast did not connect to dump1090's Beast port")
                runs.append((b_follow, b_status))
            if not connected.wait(300):        # follow's start-up (imports, calibration) before the first frame
                sys.exit("follow did not connect to dump1090's SBS port")
            sent_wall = play(bi, recorded, a.speed)
            time.sleep(3)
            for proc, _ in runs:
                proc.send_signal(signal.SIGTERM)
            for proc, _ in runs:
                proc.wait(60)
            stop.set()
            rec.join(5)
        report = {"frames": len(recorded), "speed": a.speed, "tz": a.tz, "start_min": a.start_min,
                  **describe(sbs_file, recorded, sent_wall, a.speed)}
        keys = ("messages", "reports", "tracks_started", "uavs_followed", "track_events", "skipped", "clock_jumps",
                "alerts", "reason")
        for name, (_, path) in zip(("follow", "follow_beast"), runs):
            s = json.loads(path.read_text())
            report[name] = {k: s[k] for k in keys}
        if a.beast:
            kept = report["follow"]["reports"]          # 0: dump1090 wrote no airborne position (MSG,3) at all
            report["beast_kept_of_sbs_kept"] = round(report["follow_beast"]["reports"] / kept, 4) if kept else None
        print(json.dumps(report, indent=1))
    finally:
        d1090.terminate()
        d1090.wait(10)


if __name__ == "__main__":
    main()
