"""The operator's screen, the service's side: snapshots taken in the service's thread, served by a process of
its own (:mod:`.page_server`).

The service calls :meth:`Screen.observe` after every message; at most ``rate`` times a second, and only while
a page is open or a ``data/`` file was asked for lately, it takes a :mod:`.snapshot` (in the service's thread,
the only place the live state is read), writes it as JSON and hands it to a thread that feeds the page server's
pipe. The page server -- its HTTP, its pages, their Server-Sent Events -- runs in another interpreter, so the
service shares neither its lock nor, on a machine with a core to spare, its core: the pages cost the service the
snapshot and its JSON (at most ``BUDGET`` of its time; heavier snapshots come less often than once a second).
If the page server falls behind, snapshots are skipped and counted; the service never waits for it or for a
socket. Acknowledgements from a page come back on the page server's output and wait in a queue the service
drains on its next message, writing each to the alerts file as an operator event
(:meth:`.AlertBook.acknowledge`). Safety (token, Host, Origin, CSP): :mod:`.page_server`, ``docs/screen.md``.
"""
from __future__ import annotations

import json
import logging
import queue
import secrets
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass

from ..core.errors import OutputError
from ..core.settings import check, setting
from ..core.validate import Rule
from ..feeds.feed import parse_hostport
from . import views
from .frames import write_frame

log = logging.getLogger(__name__)

BUDGET = 0.05               # of the process's time for snapshots at most: heavier ones come less often than 1/s
START_S = 20.0              # seconds the page server may take to start


@dataclass(frozen=True)
class ScreenConfig:
    """``follow --web``: where the page is served, its token, an operator's tile server; per process (outside a
    deployment's settings fingerprint)."""

    web: str | None = setting(None, option="--web", metavar="HOST:PORT",
                              help="serve the operator's screen here (e.g. 127.0.0.1:8080; docs/screen.md)")
    web_token: str | None = setting(
        None, rule=Rule("str", "16 to 128 letters, digits, '-' or '_'", pattern=r"[A-Za-z0-9_-]{16,128}",
                        special=(None,)),
        option="--web-token", metavar="TOKEN",
        help="the page's token (default: a new one, printed with the page's URL)")
    web_tiles: str | None = setting(
        None, rule=Rule("str", "a URL with {z}, {x} and {y}", pattern=r"https?://[^\s\"'<>]*\{z\}[^\s\"'<>]*",
                        special=(None,)),
        option="--web-tiles", metavar="URL",
        help="an operator's own map tiles, e.g. http://tiles.local/{z}/{x}/{y}.png (default: none, the grid only)")
    web_rate: float = setting(1.0, rule=Rule("float", "a number from 0.1 to 1", lo=0.1, hi=1.0),
                              help="snapshots a second sent to each page")

    def __post_init__(self):
        check(self)


class Screen:
    """The operator's screen of one service (or a deployment's alerts consumer). :meth:`start` binds at once (an
    address in use is an OutputError before the run) and starts the page server; :meth:`observe` is the
    service's per-message hook; :meth:`close` stops the page server."""

    def __init__(self, config: ScreenConfig):
        self.config = config
        self.host, self.port = parse_hostport(config.web, 8080, option="--web", lowest=0)
        self.token = config.web_token or secrets.token_urlsafe(18)
        self.prefix = f"/t/{self.token}/"
        self.own: Counter = Counter()                 # acks written or unknown, snapshots skipped
        self.acks: queue.SimpleQueue = queue.SimpleQueue()
        self.latest: dict = {}                        # the newest snapshot sent (its JSON text)
        self.pid: int | None = None                   # the page server's process
        self._pages, self._selected, self._served = 0, set(), {}
        self._wanted_until = -1e9                     # time.monotonic(): a data/ file was asked for lately
        self._last = -1e9
        self._acked: list[dict] = []                  # acknowledgements written since the last snapshot
        self._view = self._view_source = None
        self._cost = 0.0                              # seconds the latest snapshot took (built and written)
        self._outbox: queue.Queue = queue.Queue(1)    # the snapshot on its way to the page server
        self._published = self._took = 0              # snapshots handed over; taken by the page server
        self._ready = threading.Event()
        self._proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}{self.prefix}"

    @property
    def events(self) -> Counter:
        """Every count: the page server's (pages connected, dropped, refused; bad requests) and the service's."""
        return Counter(self._served) + self.own

    def start(self) -> Screen:
        try:
            sock = socket.create_server((self.host, self.port), reuse_port=False)
        except OSError as exc:
            raise OutputError(f"--web {self.config.web}: cannot listen ({exc.strerror or exc})") from None
        self.port = sock.getsockname()[1]                        # port 0: the one the system chose
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "rlstm_utils.screen.page_server",
                                           str(sock.fileno())], pass_fds=(sock.fileno(),),
                                          stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        finally:
            sock.close()                                         # the page server holds it now
        self.pid = self._proc.pid
        settings = {"token": self.token, "host": self.host, "port": self.port, "tiles": self.config.web_tiles,
                    "rate": self.config.web_rate}
        write_frame(self._proc.stdin, json.dumps(settings).encode())
        threading.Thread(target=self._listen, name="screen-in", daemon=True).start()
        threading.Thread(target=self._send, name="screen-out", daemon=True).start()
        if not self._ready.wait(START_S):
            self.close()
            raise OutputError(f"--web {self.config.web}: the page server did not start")
        print(f"the operator's screen: {self.url}", file=sys.stderr, flush=True)   # the token: shown once
        return self

    # -- the service's thread
    def observe(self, source) -> None:
        """The hook the service (:meth:`.Service.run`) or a deployment's alerts consumer calls after each message:
        acknowledgements written, and a snapshot sent if one is due (:mod:`.views`: what ``source`` shows)."""
        view = self._view_of(source)
        while not self.acks.empty():
            ident, by = self.acks.get_nowait()
            rec = view.acknowledge(ident, by, time.time())
            self.own["acks" if rec is not None else "acks_unknown"] += 1
            if rec is not None:
                self._acked.append(rec)
        wall = time.monotonic()
        if wall - self._last < max(1.0 / self.config.web_rate, self._cost / BUDGET) or self._proc is None:
            return
        if not self._pages and wall > self._wanted_until:     # nobody watching: no snapshot to pay for
            return
        self._last = wall
        self.publish(source)

    def publish(self, source) -> None:
        """Take a snapshot of ``source`` now and hand it to the page server (skipped, and counted, while the one
        before is still on its way)."""
        t0 = time.perf_counter()
        snap = self._view_of(source).snapshot(set(self._selected))
        snap["records"], self._acked = snap["records"] + self._acked, []
        snap["status"]["screen"] = dict(self.own)
        snap["tiles"] = self.config.web_tiles
        text = json.dumps(snap, separators=(",", ":"), allow_nan=False).encode()
        self._cost = time.perf_counter() - t0
        self.latest = {"text": text}
        try:
            self._outbox.put_nowait(text)
            self._published += 1
        except queue.Full:
            self.own["snapshots_skipped"] += 1

    def _view_of(self, source):
        if self._view is None or self._view_source is not source:
            self._view, self._view_source = views.view_of(source), source
        return self._view

    def flush(self, service, wait_s: float = 5.0) -> None:
        """Write the acknowledgements waiting and send a snapshot now, watched or not (in the service's thread);
        return once the page server has it (at most ``wait_s``): what a page asks for next is this snapshot."""
        self._last, self._wanted_until = -1e9, time.monotonic() + 1.0
        self.observe(service)
        deadline = time.monotonic() + wait_s
        while self._took < self._published and time.monotonic() < deadline and self._proc is not None:
            time.sleep(0.005)

    def close(self, service=None) -> None:
        """Stop serving; with ``service``, :meth:`flush` first (the run's end)."""
        if service is not None and self._proc is not None:
            self.flush(service)
        if self._proc is None:
            return
        try:
            self._outbox.put(None, timeout=5)                    # after the last snapshot: the end of its input
            self._proc.wait(5)
        except (queue.Full, subprocess.TimeoutExpired):
            self._proc.kill()
            self._proc.wait()
        self._proc = None

    # -- the threads that talk to the page server
    def _send(self) -> None:
        stream = self._proc.stdin
        while (text := self._outbox.get()) is not None:
            try:
                write_frame(stream, text)
            except (BrokenPipeError, ValueError):
                log.warning("the operator's screen: its page server has stopped; the service goes on without it")
                return
        try:
            stream.close()
        except BrokenPipeError:
            pass

    def _listen(self) -> None:
        for line in self._proc.stdout:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if "took" in msg:
                self._took = int(msg["took"])
            elif "ack" in msg:
                self.acks.put((str(msg["ack"][0]), str(msg["ack"][1])))
            elif "state" in msg:
                s = msg["state"]
                self._served, self._pages = s["events"], s["pages"]
                self._selected, self._wanted_until = set(s["selected"]), s["wanted_until"]
                if s.get("fresh"):
                    self._last = -1e9                        # a new page, a selection, a poll: a snapshot now
            elif msg.get("ready"):
                self._ready.set()


__all__ = ["Screen", "ScreenConfig"]
