"""The operator's screen: a small asyncio HTTP server in its own thread, fed snapshots by the service.

The service calls :meth:`Screen.observe` after every message; at most ``rate`` times a second it takes a
:mod:`.snapshot` (in the service's thread, the only place the live state is read) and hands it to the server's
event loop, which sends it to every page as one Server-Sent Event. A page that cannot keep up (its queue of
``QUEUE`` snapshots full: a slow or stuck browser) is dropped and counted; the service never waits for a
socket. Acknowledgements from a page wait in a queue the service drains on its next message and writes to the
alerts file as operator events (:meth:`.AlertBook.acknowledge`).

Safe by default (``docs/screen.md``): everything is served under ``/t/<token>/`` (a token generated when none
is given, printed with the URL), compared in constant time; the Host header must name this machine (no DNS
rebinding); an acknowledgement must come from the page's own Origin; a strict Content-Security-Policy, no
referrer (the token never reaches a tile server), and the page writes every feed string as text, never as
HTML. No CDN: the page's script and styles are files of the package.
"""
from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import queue
import secrets
import socket
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from importlib import resources
from urllib.parse import parse_qs, urlsplit

from ..core.errors import OutputError
from ..core.settings import check, setting
from ..core.validate import Rule
from ..feeds.feed import parse_hostport
from . import snapshot, views

log = logging.getLogger(__name__)

QUEUE = 2                    # snapshots waiting for one page at most; one more and the page is dropped
MAX_CLIENTS = 32             # pages at once (more: 503)
BUDGET = 0.05               # of the process's time for snapshots at most: heavier ones come less often than 1/s
SEND_BUFFER = 262_144        # bytes the kernel holds for one page (a snapshot of 2,000 UAVs is ~0.6 MB)
MAX_HEAD = 16_384            # bytes of a request's line and headers
MAX_BODY = 4_096             # bytes of an acknowledgement's body
RECENT = 200                 # alert records a page gets when it connects (the newest)
STATIC = {"index.html": "text/html; charset=utf-8", "app.js": "text/javascript; charset=utf-8",
          "app.css": "text/css; charset=utf-8", "LICENSE.txt": "text/plain; charset=utf-8"}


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


def _allowed_hosts(host: str, port: int) -> set[str]:
    names = {host, "localhost", "127.0.0.1", "::1", socket.gethostname(), socket.getfqdn()}
    return {f"{n}:{port}".lower() for n in names} | {f"[{n}]:{port}" for n in names if ":" in n}


def _is_ip_literal(host: str) -> bool:
    try:
        ipaddress.ip_address(host.strip("[]"))
        return True
    except ValueError:
        return False


class Screen:
    """The page's server. :meth:`start` binds at once (an address in use is an OutputError before the run);
    :meth:`attach` returns the service's per-message hook; :meth:`close` stops the server."""

    def __init__(self, config: ScreenConfig):
        self.config = config
        self.host, self.port = parse_hostport(config.web, 8080, option="--web", lowest=0)
        self.token = config.web_token or secrets.token_urlsafe(18)
        self.prefix = f"/t/{self.token}/"
        self.events: Counter = Counter()              # pages connected, dropped, refused; acks
        self.recent: deque = deque(maxlen=RECENT)     # the newest alert records, for a page that connects
        self.acks: queue.SimpleQueue = queue.SimpleQueue()
        self.selected: dict[int, str] = {}            # page -> the track it selected (its predictions are sent)
        self.clients: dict[int, asyncio.Queue] = {}
        self.latest: dict = {}                        # the newest snapshot (JSON text by part)
        self._last = -1e9
        self._seen = 0                                # alert records of the service sent so far
        self._acked: list[dict] = []                  # acknowledgements written since the last snapshot
        self._writers: dict[int, asyncio.StreamWriter] = {}
        self._view = self._view_source = None
        self._build = self._cost = 0.0                # seconds the latest snapshot took to build, and to send
        self._wanted_until = -1e9                     # a data/ file was asked for lately: keep snapshots coming
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._sock: socket.socket | None = None

    # -- the service's side
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}{self.prefix}"

    def start(self) -> Screen:
        try:
            self._sock = socket.create_server((self.host, self.port), reuse_port=False)
        except OSError as exc:
            raise OutputError(f"--web {self.config.web}: cannot listen ({exc.strerror or exc})") from None
        self.port = self._sock.getsockname()[1]                   # port 0: the one the system chose
        self._allowed = _allowed_hosts(self.host, self.port)
        ready = threading.Event()
        self._thread = threading.Thread(target=self._serve, args=(ready,), name="screen", daemon=True)
        self._thread.start()
        ready.wait(10)
        print(f"the operator's screen: {self.url}", file=sys.stderr, flush=True)   # the token: shown once
        return self

    def observe(self, source) -> None:
        """The hook the service (:meth:`.Service.run`) or a deployment's alerts consumer calls after each message:
        acknowledgements written, and a snapshot sent if one is due (:mod:`.views`: what ``source`` shows)."""
        view = self._view_of(source)
        while not self.acks.empty():
            ident, by = self.acks.get_nowait()
            rec = view.acknowledge(ident, by, time.time())
            self.events["acks" if rec is not None else "acks_unknown"] += 1
            if rec is not None:
                self._acked.append(rec)
        wall = time.perf_counter()
        if wall - self._last < max(1.0 / self.config.web_rate, self._cost / BUDGET) or self._loop is None:
            return
        if not self.clients and wall > self._wanted_until:     # nobody watching: no snapshot to pay for
            return
        self._last = wall
        self.publish(source)

    def publish(self, source) -> None:
        """Take a snapshot of ``source`` now and send it to every page."""
        t0 = time.perf_counter()
        snap = self._view_of(source).snapshot(set(self.selected.values()))
        self._build = time.perf_counter() - t0
        snap["records"], self._acked = snap["records"] + self._acked, []
        snap["status"]["screen"] = dict(self.events)
        snap["tiles"] = self.config.web_tiles
        self._loop.call_soon_threadsafe(self._fanout, snap)

    def _view_of(self, source):
        if self._view is None or self._view_source is not source:
            self._view, self._view_source = views.view_of(source), source
        return self._view

    def flush(self, service) -> None:
        """Write the acknowledgements waiting and send a snapshot now, watched or not (in the service's thread)."""
        self._last, self._wanted_until = -1e9, time.perf_counter() + 1.0
        self.observe(service)

    def close(self, service=None) -> None:
        """Stop serving; with ``service``, :meth:`flush` first (the run's end)."""
        if service is not None and self._loop is not None:
            self.flush(service)
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._loop.stop)
        if self._thread is not None:
            self._thread.join(5)
        if self._sock is not None:
            self._sock.close()

    # -- the server's side (its own thread)
    def _serve(self, ready: threading.Event) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        self._loop = loop

        async def main():
            return await asyncio.start_server(self._handle, sock=self._sock, limit=MAX_HEAD)

        server = loop.run_until_complete(main())
        ready.set()
        try:
            loop.run_forever()
        finally:
            server.close()
            for task in asyncio.all_tasks(loop):
                task.cancel()
            loop.run_until_complete(asyncio.sleep(0))
            loop.close()

    def _fanout(self, snap: dict) -> None:
        self.recent.extend(snap["records"])
        t0 = time.perf_counter()
        text = json.dumps(snap, separators=(",", ":"), allow_nan=False)
        self._cost = self._build + time.perf_counter() - t0         # what one snapshot took of the process
        self.latest = {"snap": snap, "text": text}
        for cid, q in list(self.clients.items()):
            if q.full():                                # a page that cannot keep up: dropped, counted
                self.events["dropped_slow"] += 1
                self.clients.pop(cid, None)
                self.selected.pop(cid, None)
                self._writers.pop(cid).transport.abort()
                continue
            q.put_nowait(text)

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10)
            method, target, headers = _parse_head(head)
            await self._route(method, target, headers, reader, writer)
        except (TimeoutError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, ValueError, ConnectionError):
            self.events["bad_requests"] += 1
        finally:
            if not writer.transport.is_closing():
                writer.close()

    async def _route(self, method, target, headers, reader, writer) -> None:
        url = urlsplit(target)
        host = headers.get("host", "").lower()
        if host not in self._allowed and not _is_ip_literal(host.rsplit(":", 1)[0]):
            return _reply(writer, 421, "text/plain", b"this server does not answer to that host name\n")
        if url.path == "/favicon.ico":                # a browser asks for it: none, and no error in its console
            return _reply(writer, 204, "image/x-icon", b"")
        if not url.path.startswith("/t/"):
            return _reply(writer, 404, "text/plain", b"not found\n")
        token, _, rest = url.path[3:].partition("/")
        if not hmac.compare_digest(token.encode(), self.token.encode()):
            self.events["bad_token"] += 1
            return _reply(writer, 403, "text/plain", b"wrong token\n")
        if method == "POST" and rest == "ack":
            return await self._ack(headers, reader, writer)
        if method != "GET":
            return _reply(writer, 405, "text/plain", b"GET, or POST ack\n")
        if rest in ("", "index.html"):
            rest = "static/index.html"
        if rest.startswith("static/") and rest[7:] in STATIC:
            body = resources.files(__package__).joinpath("static", rest[7:]).read_bytes()
            return _reply(writer, 200, STATIC[rest[7:]], body, csp=self._csp())
        if rest == "events":
            return await self._events(writer)
        if rest == "select":                          # ?page=<its number>&hex=<track>: that track's predictions
            q = parse_qs(url.query)
            page, hex_ = q.get("page", [""])[0], q.get("hex", [""])[0][:32]
            if page.isdigit() and int(page) in self.clients:
                self.selected[int(page)] = hex_
                return _reply(writer, 200, "application/json", b'{"selected": true}')
            return _reply(writer, 404, "text/plain", b"no such page\n")
        if rest.startswith("data/"):
            return self._data(rest[5:], writer)
        return _reply(writer, 404, "text/plain", b"not found\n")

    def _csp(self) -> str:
        tiles = ""
        if self.config.web_tiles:
            u = urlsplit(self.config.web_tiles.replace("{", "").replace("}", ""))
            tiles = f" {u.scheme}://{u.netloc}"
        return (f"default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; img-src 'self'{tiles}; "
                "base-uri 'none'; form-action 'none'; frame-ancestors 'none'")

    def _data(self, name: str, writer) -> None:
        self._wanted_until = time.perf_counter() + 10.0          # tar1090 polls every second
        snap = self.latest.get("snap")
        if name == "aircraft.json" and snap is not None:
            body = snapshot.aircraft_from(snap["tracks"], snap["status"])
        elif name == "receiver.json" and snap is not None:
            body = snapshot.receiver_from(snap["status"], int(1000 / self.config.web_rate))
        elif name == "alerts.json" and snap is not None:
            body = {"open": snap["open"], "recent": list(self.recent)}
        else:
            return _reply(writer, 404, "text/plain", b"no such file (or nothing received yet)\n")
        return _reply(writer, 200, "application/json", json.dumps(body).encode())

    async def _events(self, writer) -> None:
        if len(self.clients) >= MAX_CLIENTS:
            self.events["refused_full"] += 1
            return _reply(writer, 503, "text/plain", b"too many pages open\n")
        cid = id(writer)
        sock = writer.get_extra_info("socket")
        if sock is not None:                          # a fixed kernel buffer (no autotuning to megabytes): a page
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)   # that stops reading is seen soon
        q: asyncio.Queue = asyncio.Queue(QUEUE)
        self.clients[cid] = q
        self._writers[cid] = writer
        self.events["connected"] += 1
        self._last = -1e9                             # a snapshot at the service's next message
        writer.write(b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\n"
                     b"X-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n")
        hello = {"page": cid, "recent": list(self.recent), "tiles": self.config.web_tiles,
                 "rate": self.config.web_rate}
        writer.write(f"event: hello\ndata: {json.dumps(hello)}\n\n".encode())
        if "text" in self.latest:
            writer.write(f"data: {self.latest['text']}\n\n".encode())
        try:
            await writer.drain()
            while True:
                text = await q.get()
                writer.write(f"data: {text}\n\n".encode())
                await writer.drain()
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            self.clients.pop(cid, None)
            self.selected.pop(cid, None)
            self._writers.pop(cid, None)

    async def _ack(self, headers, reader, writer) -> None:
        host = headers.get("host", "")
        if headers.get("origin") != f"http://{host}":
            self.events["ack_refused_origin"] += 1
            return _reply(writer, 403, "text/plain", b"an acknowledgement comes from the page itself\n")
        try:
            n = int(headers.get("content-length", "0"))
        except ValueError:
            n = -1
        if not 0 < n <= MAX_BODY or headers.get("content-type", "").split(";")[0] != "application/json":
            return _reply(writer, 400, "text/plain", b"a JSON body of at most 4 KB\n")
        try:
            body = json.loads(await asyncio.wait_for(reader.readexactly(n), 10))
            ident, by = str(body["id"])[:200], str(body.get("by") or "operator")[:40]
        except (ValueError, KeyError, TypeError):
            return _reply(writer, 400, "text/plain", b'expected {"id": "<alert id>", "by": "<name>"}\n')
        self.acks.put((ident, by))
        return _reply(writer, 202, "application/json", b'{"queued": true}')


def _parse_head(head: bytes) -> tuple[str, str, dict]:
    lines = head.decode("latin-1").split("\r\n")
    method, target, version = lines[0].split(" ", 2)
    if not version.startswith("HTTP/1."):
        raise ValueError(version)
    headers = {}
    for line in lines[1:]:
        if line:
            k, _, v = line.partition(":")
            headers[k.strip().lower()] = v.strip()
    return method, target, headers


def _reply(writer, code: int, kind: str, body: bytes, csp: str | None = None) -> None:
    reason = {200: "OK", 202: "Accepted", 204: "No Content", 400: "Bad Request", 403: "Forbidden", 404: "Not Found",
              405: "Method Not Allowed", 421: "Misdirected Request", 503: "Service Unavailable"}[code]
    head = [f"HTTP/1.1 {code} {reason}", f"Content-Type: {kind}", f"Content-Length: {len(body)}",
            "Cache-Control: no-store", "X-Content-Type-Options: nosniff", "Referrer-Policy: no-referrer",
            "Connection: close"]
    if csp:
        head.append(f"Content-Security-Policy: {csp}")
    writer.write(("\r\n".join(head) + "\r\n\r\n").encode() + body)


__all__ = ["Screen", "ScreenConfig"]
