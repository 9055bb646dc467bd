"""The page's HTTP server, in a process of its own (``python -m rlstm_utils.screen.page_server``, started by
:class:`.server.Screen`): the service's interpreter never runs a line of it, so neither its lock nor its core is
shared with the pages.

It inherits the listening socket (its file descriptor: the one argument) and talks to the service over two
pipes. On its standard input, frames of a 4-byte big-endian length and a payload: first its settings as JSON (the
token among them: never on a command line, which every local user can read), then each snapshot as JSON text. On
its standard output, one JSON object a line: ``{"ack": [id, by]}`` for an operator's acknowledgement,
``{"took": n}`` once it has the service's n-th snapshot, ``{"state": ...}`` when what the service must know changes
(pages open, tracks they selected, a ``data/`` file asked for lately, its counts; ``"fresh": true`` asks for a
snapshot now). End of input: it stops.

Everything a page sees goes through here (``docs/screen.md``): ``/t/<token>/`` compared in constant time, the
Host header (no DNS rebinding), the page's Origin for an acknowledgement, a strict Content-Security-Policy, no
referrer; a page that cannot keep up (``QUEUE`` snapshots waiting) is dropped and counted.
"""
from __future__ import annotations

import argparse
import asyncio
import hmac
import ipaddress
import json
import socket
import sys
import threading
import time
from collections import Counter, deque
from importlib import resources
from urllib.parse import parse_qs, urlsplit

from . import snapshot
from .frames import read_frame

QUEUE = 2                    # snapshots waiting for one page at most; one more and the page is dropped
MAX_CLIENTS = 32             # pages at once (more: 503)
SEND_BUFFER = 262_144        # bytes the kernel holds for one page (a snapshot of 2,000 UAVs is ~0.6 MB)
MAX_HEAD = 16_384            # bytes of a request's line and headers
MAX_BODY = 4_096             # bytes of an acknowledgement's body
RECENT = 200                 # alert records a page gets when it connects (the newest)
WANTED_S = 10.0              # a data/ file asked for keeps snapshots coming this long (tar1090 polls every second)
STATE_EVERY_S = 0.1          # how often a changed state is reported to the service at most
STATIC = {"index.html": "text/html; charset=utf-8", "app.js": "text/javascript; charset=utf-8",
          "app.css": "text/css; charset=utf-8", "LICENSE.txt": "text/plain; charset=utf-8"}
def allowed_hosts(host: str, port: int) -> set[str]:
    """The Host headers this server answers to."""
    names = {host, "localhost", "127.0.0.1", "::1", socket.gethostname(), socket.getfqdn()}
    return {f"{n}:{port}".lower() for n in names} | {f"[{n}]:{port}" for n in names if ":" in n}


def _is_ip_literal(host: str) -> bool:
    try:
        ipaddress.ip_address(host.strip("[]"))
        return True
    except ValueError:
        return False


class PageServer:
    """The pages of one screen: ``settings`` (token, host, port, tiles, rate) from the service's first frame."""

    def __init__(self, sock: socket.socket, settings: dict, out=None):
        self.sock, self.out = sock, out if out is not None else sys.stdout.buffer
        self.token, self.tiles, self.rate = settings["token"], settings.get("tiles"), settings["rate"]
        self.prefix = f"/t/{self.token}/"
        self.allowed = allowed_hosts(settings["host"], settings["port"])
        self.events: Counter = Counter()              # pages connected, dropped, refused; bad requests
        self.recent: deque = deque(maxlen=RECENT)     # the newest alert records, for a page that connects
        self.selected: dict[int, str] = {}            # page -> the track it selected (its predictions are sent)
        self.clients: dict[int, asyncio.Queue] = {}
        self.latest: dict = {}                        # the newest snapshot: as sent, and its parts
        self.wanted_until = -1e9                      # time.monotonic(): a data/ file was asked for lately
        self._writers: dict[int, asyncio.StreamWriter] = {}
        self._said = None
        self.taken = 0                                # snapshots taken from the service
        self.loop: asyncio.AbstractEventLoop | None = None

    # -- to the service
    def _say(self, msg: dict) -> None:
        self.out.write(json.dumps(msg).encode() + b"\n")
        self.out.flush()

    def _state(self) -> dict:
        return {"events": dict(self.events), "selected": sorted(set(self.selected.values())),
                "pages": len(self.clients), "wanted_until": self.wanted_until}

    def report(self, fresh: bool = False) -> None:
        """Tell the service the state now, if it changed (``fresh``: and ask for a snapshot now)."""
        state = self._state()
        if fresh or state != self._said:
            self._said = state
            self._say({"state": {**state, "fresh": fresh}})

    async def _report_changes(self) -> None:
        while True:
            await asyncio.sleep(STATE_EVERY_S)
            self.report()

    # -- from the service
    def take(self, text: bytes) -> None:
        """A snapshot from the service: kept for data/ and a new page, sent to every page."""
        snap = json.loads(text)
        self.recent.extend(snap["records"])
        snap["status"]["screen"] = {**snap["status"].get("screen", {}), **self.events}
        out = json.dumps(snap, separators=(",", ":"), allow_nan=False)
        self.latest = {"snap": snap, "text": out}
        for cid, q in list(self.clients.items()):
            if q.full():                                # a page that cannot keep up: dropped, counted
                self.events["dropped_slow"] += 1
                self.clients.pop(cid, None)
                self.selected.pop(cid, None)
                self._writers.pop(cid).transport.abort()
                continue
            q.put_nowait(out)
        self.taken += 1
        self._say({"took": self.taken})               # the service's flush waits for this

    def serve(self, frames) -> None:
        """Serve until ``frames`` (the service's snapshots, an iterator of bytes read in a thread) ends."""
        loop = self.loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)

        def read():
            for text in frames:
                loop.call_soon_threadsafe(self.take, text)
            loop.call_soon_threadsafe(loop.stop)

        server = loop.run_until_complete(asyncio.start_server(self._handle, sock=self.sock, limit=MAX_HEAD))
        reporter = loop.create_task(self._report_changes())
        self._say({"ready": True})
        threading.Thread(target=read, name="snapshots", daemon=True).start()
        try:
            loop.run_forever()
        finally:
            reporter.cancel()
            server.close()
            for task in asyncio.all_tasks(loop):
                task.cancel()
            loop.run_until_complete(asyncio.sleep(0))
            loop.close()

    # -- the pages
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
        if host not in self.allowed and not _is_ip_literal(host.rsplit(":", 1)[0]):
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
                self.report(fresh=True)
                return _reply(writer, 200, "application/json", b'{"selected": true}')
            return _reply(writer, 404, "text/plain", b"no such page\n")
        if rest.startswith("data/"):
            return self._data(rest[5:], writer)
        return _reply(writer, 404, "text/plain", b"not found\n")

    def _csp(self) -> str:
        tiles = ""
        if self.tiles:
            u = urlsplit(self.tiles.replace("{", "").replace("}", ""))
            tiles = f" {u.scheme}://{u.netloc}"
        return (f"default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; img-src 'self'{tiles}; "
                "base-uri 'none'; form-action 'none'; frame-ancestors 'none'")

    def _data(self, name: str, writer) -> None:
        fresh = time.monotonic() > self.wanted_until
        self.wanted_until = time.monotonic() + WANTED_S
        self.report(fresh=fresh)                      # snapshots again, if none were being made
        snap = self.latest.get("snap")
        if name == "aircraft.json" and snap is not None:
            body = snapshot.aircraft_from(snap["tracks"], snap["status"])
        elif name == "receiver.json" and snap is not None:
            body = snapshot.receiver_from(snap["status"], int(1000 / self.rate))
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
        self.report(fresh=True)                       # a snapshot at the service's next message
        writer.write(b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\n"
                     b"X-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n")
        hello = {"page": cid, "recent": list(self.recent), "tiles": self.tiles, "rate": self.rate}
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
        self._say({"ack": [ident, by]})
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="the operator's screen's page server (started by follow --web)")
    p.add_argument("fd", type=int, help="the listening socket's file descriptor, inherited")
    args = p.parse_args(argv)
    stdin = sys.stdin.buffer
    first = read_frame(stdin)
    if first is None:
        return 1
    sock = socket.socket(fileno=args.fd)

    def frames():
        while (frame := read_frame(stdin)) is not None:
            yield frame

    PageServer(sock, json.loads(first)).serve(frames())
    return 0


if __name__ == "__main__":
    sys.exit(main())
