"""The operator's screen (``follow --web``): its endpoints, its safety, and the page in headless Chromium.

A service in a thread follows three UAVs: A hovers, B flies at it, hovers 30 m away (an alert opens and stays
open), then leaves (the alert closes); C, far away, carries a hostile callsign. The browser part runs when
Chromium, chromium-driver and selenium are installed (under ``RLSTM_REQUIRE_ALL=1`` a missing one fails)."""
import http.client
import json
import os
import socket
import threading
import time

import labpage
import nodefeed
import pytest

from rlstm_utils.feeds.sbs import DEFAULT_BASE, Callsign, Position
from rlstm_utils.screen import Screen, ScreenConfig, snapshot
from rlstm_utils.surveillance import predict
from rlstm_utils.surveillance.service import Service, ServiceConfig
from rlstm_utils.surveillance.sink import AlertFile

TOKEN = "test-token-0123456789"
HOSTILE = '<img src=x onerror="window.__pwned=1">'
T0 = DEFAULT_BASE.timestamp()
M = 1 / 111_000.0                                    # degrees of latitude per metre, near enough


def _feed(pace: float, hold_s: float = 30.0, gate=None):
    """A hovering, B arriving from 400 m north at 10 m/s, hovering 30 m north of A for ``hold_s``, leaving east at
    15 m/s; C 3 km away. One report a second each, ``pace`` wall seconds apart; ``gate()`` called as B leaves."""
    b_north, b_east = 400.0, 0.0
    for k in range(int(40 + hold_s + 40)):
        t = T0 + k
        if k < 37:
            b_north = 400.0 - 10.0 * k
        elif k >= 37 + hold_s:
            b_east += 15.0
        if gate is not None and k == int(37 + hold_s):
            gate()
        yield Position("AAAAAA", t, 36.0, 120.0, 100.0)
        yield Position("BBBBBB", t + 0.2, 36.0 + b_north * M, 120.0 + b_east * M * 1.24, 100.0)
        yield Position("C0FFEE", t + 0.4, 36.03, 120.0 + 0.3 * k * M, 100.0)
        if k == 1:
            yield Callsign("C0FFEE", t + 0.5, HOSTILE)      # after its first report: the track exists
        if pace:
            time.sleep(pace)


@pytest.fixture
def served(tmp_path):
    """The screen on a free loopback port over a service (the Kalman filter, the probability probe with a fixed
    spread) following :func:`_feed` in a thread; with ``gated`` the
    feed waits, a snapshot sent, as B is about to leave, until ``box["release"]`` is set."""
    box = {}

    def start(pace=0.05, hold_s=30.0, gated=False):
        service = Service(ServiceConfig(status_every_s=0, probe="probability"), motion=predict.motion("kf"),
                          spread=nodefeed.SPREAD, alerts_out=AlertFile(tmp_path / "al.jsonl"), origin=(36.0, 120.0))
        screen = Screen(ScreenConfig(web="127.0.0.1:0", web_token=TOKEN)).start()
        done, release = threading.Event(), threading.Event()

        def gate():
            screen.flush(service)                           # the feed's thread: the service's own
            release.wait(60)

        def follow():
            try:
                service.run(_feed(pace, hold_s, gate if gated else None), observe=screen.observe)
                screen.flush(service)
            finally:
                done.set()
        threading.Thread(target=follow, daemon=True).start()
        box.update(service=service, screen=screen, done=done, release=release, alerts=tmp_path / "al.jsonl")
        return box
    yield start
    if box:
        box["release"].set()
        box["done"].wait(60)
        box["screen"].close()
        box["service"].alerts.out.close()


def _get(screen, path, host=None, **headers):
    c = http.client.HTTPConnection("127.0.0.1", screen.port, timeout=10)
    c.request("GET", path, headers={"Host": host or f"127.0.0.1:{screen.port}", **headers})
    r = c.getresponse()
    return r.status, r.read()


def _post(screen, path, body, origin="same"):
    c = http.client.HTTPConnection("127.0.0.1", screen.port, timeout=10)
    host = f"127.0.0.1:{screen.port}"
    headers = {"Host": host, "Content-Type": "application/json"}
    if origin:
        headers["Origin"] = f"http://{host}" if origin == "same" else origin
    c.request("POST", path, body=json.dumps(body), headers=headers)
    r = c.getresponse()
    return r.status, r.read()


def _records(path):
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def _wait(what, fn, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not (value := fn()):
        assert time.monotonic() < deadline, f"waited {timeout:.0f} s for {what}"
        time.sleep(0.05)
    return value


def test_the_endpoints_speak_readsb_and_refuse_a_wrong_token_host_or_origin(served):
    box = served(pace=0.0)
    box["done"].wait(60)
    screen, p = box["screen"], f"/t/{TOKEN}/"
    code, body = _get(screen, p + "data/aircraft.json")
    assert code == 200
    doc = json.loads(body)
    assert set(doc) == {"now", "messages", "aircraft"} and doc["messages"] > 0
    b = next(a for a in doc["aircraft"] if a["hex"] == "bbbbbb")          # readsb: lower-case hex, feet, knots
    assert b["alt_geom"] == round(100 / 0.3048) and b["gs"] == pytest.approx(15 / 0.514444, rel=0.02)
    assert b["track"] == pytest.approx(90, abs=2) and b["seen"] >= 0 and {"lat", "lon", "seen_pos"} <= set(b)
    receiver = json.loads(_get(screen, p + "data/receiver.json")[1])
    assert receiver["refresh"] == 1000 and receiver["lat"] == 36.0
    alerts = json.loads(_get(screen, p + "data/alerts.json")[1])
    assert [r["state"] for r in alerts["recent"]][:1] == ["new"]
    assert _get(screen, "/t/wrong-token-0123456789/data/aircraft.json")[0] == 403
    assert _get(screen, p, host=f"rebound.example:{screen.port}")[0] == 421      # DNS rebinding
    assert _get(screen, "/")[0] == 404
    code, body = _get(screen, p)
    assert code == 200 and b"app.js" in body
    assert _post(screen, p + "ack", {"id": "x"}, origin=None)[0] == 403            # no Origin: not from the page
    assert _post(screen, p + "ack", {"id": "x"}, origin="http://evil.example")[0] == 403


def test_an_acknowledgement_is_an_operator_event_in_the_alerts_file_and_changes_no_alert(served):
    box = served(pace=0.02)
    screen = box["screen"]
    new = _wait("an alert", lambda: [r for r in _records(box["alerts"]) if r["state"] == "new"])[0]
    assert _post(screen, f"/t/{TOKEN}/ack", {"id": new["id"], "by": "J. Doe"})[0] == 202
    assert _post(screen, f"/t/{TOKEN}/ack", {"id": "no-such-alert", "by": "J. Doe"})[0] == 202   # queued...
    box["done"].wait(60)
    records = _records(box["alerts"])
    acks = [r for r in records if r["state"] == "ack"]
    assert [(r["id"], r["by"], r["schema"]) for r in acks] == [(new["id"], "J. Doe", 2)]     # ...not written
    probe = [r for r in records if r["state"] != "ack"]
    assert [r["state"] for r in probe if r["id"] == new["id"]][-1] == "closed"
    assert screen.events["acks"] == 1 and screen.events["acks_unknown"] == 1
    assert box["service"].summary()["alerts_acknowledged"] == 1


def test_a_stuck_page_is_dropped_and_never_stalls_the_service(served):
    box = served(pace=0.0)
    assert box["done"].wait(60)
    screen, service = box["screen"], box["service"]
    stuck = socket.socket()
    stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)       # before connecting: a small window
    stuck.connect(("127.0.0.1", screen.port))
    stuck.sendall(f"GET /t/{TOKEN}/events HTTP/1.1\r\nHost: 127.0.0.1:{screen.port}\r\n\r\n".encode())
    _wait("the page connected", lambda: screen.events["connected"] == 1, 10)
    for _ in range(5000):                     # snapshots far beyond what the socket holds, never read: each
        screen.publish(service)               # publish returns at once (the server's loop does the sending)
        time.sleep(0.001)
        if screen.events["dropped_slow"]:
            break
    _wait("the stuck page dropped", lambda: screen.events["dropped_slow"] >= 1, 10)
    assert _get(screen, f"/t/{TOKEN}/data/aircraft.json")[0] == 200       # the server goes on
    stuck.close()


def test_the_snapshot_gives_the_predicted_path_with_the_probes_radius(served):
    box = served(pace=0.0)
    assert box["done"].wait(60)
    rows = snapshot.predictions(box["service"], ["AAAAAA", "BBBBBB"])["AAAAAA"]
    assert rows[0][0] == 0.0 and rows[0][4] == 0.0                    # the last report first
    taus, radii = [r[0] for r in rows], [r[4] for r in rows]
    assert taus == sorted(taus) and all(r > 0 for r in radii[1:]) and radii[-1] >= radii[1]


def _browser_tools():
    found = labpage.tools()
    if isinstance(found, str):
        if os.environ.get("RLSTM_REQUIRE_ALL") == "1":
            pytest.fail(f"the screen's browser test is required (RLSTM_REQUIRE_ALL=1): {found}")
        pytest.skip(found)
    return found


OPEN_ROWS = "return Array.from(document.querySelectorAll('#open tr.alert')).map(r => r.dataset.id)"
CLOSED_ROWS = "return Array.from(document.querySelectorAll('#closed tbody tr')).map(r => r.dataset.id)"


def _has(rows: str, ident: str) -> str:
    return f"return ({rows[7:]}).includes('{ident}')"


def test_the_page_shows_tracks_alerts_paths_and_acknowledges_in_a_browser(served, tmp_path):
    chromium, chromedriver = _browser_tools()
    driver = labpage.browser(chromium, chromedriver, tmp_path / "profile", width=1200, height=800)
    try:
        box = served(pace=0.05, hold_s=25.0, gated=True)
        screen = box["screen"]
        driver.get(screen.url)
        labpage.wait_for(driver, "return window.__screen.state.tracks.length >= 2", 30, "the tracks")
        new = _wait("an alert", lambda: [r for r in _records(box["alerts"]) if r["state"] == "new"])[0]
        written = time.monotonic()
        labpage.wait_for(driver, _has(OPEN_ROWS, new["id"]), 10, "the alert on the page")
        shown_after = time.monotonic() - written
        row = f"document.querySelector('#open tr[data-id=\"{new['id']}\"]')"
        driver.execute_script(f"{row}.click()")
        paths = labpage.wait_for(driver, "const s = window.__screen.state; return s.selAlert && s.pred.AAAAAA && "
                                         "s.pred.BBBBBB && [s.pred.AAAAAA.length, s.pred.BBBBBB.length]", 10, "paths")
        assert min(paths) >= 2
        driver.execute_script(f"{row}.querySelector('button.ack').click()")
        box["release"].set()                                    # B leaves: the alert closes
        _wait("the acknowledgement in the alerts file",
              lambda: [r for r in _records(box["alerts"]) if r["state"] == "ack" and r["id"] == new["id"]], 20)
        labpage.wait_for(driver, _has(CLOSED_ROWS, new["id"]), 30, "the alert closed")
        assert new["id"] not in driver.execute_script(OPEN_ROWS)
        driver.execute_script("window.__screen.select('C0FFEE')")
        shown = labpage.wait_for(driver, "return document.getElementById('track').textContent", 5, "the track")
        assert HOSTILE in shown and driver.execute_script("return window.__pwned") is None   # text, never HTML
        assert not [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        print(f"alert on the page {shown_after:.2f} s after it was written")
    finally:
        driver.quit()


def test_nobody_watching_costs_no_snapshot_and_a_poll_of_aircraft_json_starts_them(tmp_path):
    service = Service(ServiceConfig(status_every_s=0, probe="probability"), motion=predict.motion("kf"),
                      spread=nodefeed.SPREAD, origin=(36.0, 120.0))
    screen = Screen(ScreenConfig(web="127.0.0.1:0", web_token=TOKEN)).start()
    try:
        for msg in _feed(0.0, hold_s=5.0):
            service.step(msg)
            screen.observe(service)
        assert screen.latest == {}                                    # no page, no poll: nothing built
        assert _get(screen, f"/t/{TOKEN}/data/aircraft.json")[0] == 404      # nothing yet, but now wanted
        _wait("a snapshot", lambda: screen.observe(service) or "text" in screen.latest, 10)   # as its next report
        _wait("the snapshot served", lambda: _get(screen, f"/t/{TOKEN}/data/aircraft.json")[0] == 200, 10)
        assert json.loads(_get(screen, f"/t/{TOKEN}/data/aircraft.json")[1])["aircraft"]
    finally:
        screen.close()


def test_the_page_server_starts_as_a_module_without_warnings():
    """``python -m rlstm_utils.screen.page_server``: no module of the package imports it first (runpy would warn),
    and with no settings on its input it stops at once."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-W", "error", "-m", "rlstm_utils.screen.page_server", "0"],
                          input=b"", capture_output=True, timeout=60)
    assert done.returncode == 1 and b"Warning" not in done.stderr, done.stderr.decode()
