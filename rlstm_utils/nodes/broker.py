"""The broker: NATS with JetStream. Streams, subjects, the connection, and a local ``nats-server``.

Two streams, file storage: ``RLSTM_REPORTS`` (``rlstm.reports.<block>``, one message per batch and block)
and ``RLSTM_ALERTS`` (``rlstm.alerts.records``, one message per alert record; ``rlstm.alerts.progress``,
``"<block> <feed time>"`` after each batch a node took; ``rlstm.alerts.done``, one per node that reached
the end of the input). Every message carries a de-duplication id
(``Nats-Msg-Id``): a batch ``<block>/<n>``, an alert record its id, state and time, so a publisher that
repeats itself after a crash stores nothing twice within the streams' ``duplicate_window``.

The nodes' snapshots (their service's whole state at a batch, :mod:`.node`) lie in the object store
``rlstm_snapshots``. They are pickles, unpickled only when their seal verifies (:mod:`.seal`: every
message and snapshot carries an HMAC under the deployment key, and what does not verify is refused).

Authentication: ``--token`` or ``--user``/``--password`` (or ``NATS_TOKEN``, ``NATS_USER``,
``NATS_PASSWORD``); a broker that is not on the loopback is refused without them, and ``tls://`` URLs use
TLS with the system's certificate authorities (``--tls-ca FILE`` for a private one).
"""
from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import json
import logging
import os
import shutil
import socket
import ssl
import subprocess
import tempfile
import time
from pathlib import Path
from urllib.parse import urlsplit

from ..core.errors import ConfigError, FeedError

REPORTS, ALERTS, SNAPSHOTS = "RLSTM_REPORTS", "RLSTM_ALERTS", "rlstm_snapshots"
ALERT_SUBJECT, DONE_SUBJECT, PROGRESS_SUBJECT = "rlstm.alerts.records", "rlstm.alerts.done", "rlstm.alerts.progress"
DUPLICATE_WINDOW_S = 600.0          # seconds the broker remembers de-duplication ids
RETAIN_S = 24 * 3600.0              # seconds the streams keep messages (the replay a restarted node needs)
SERVER = "nats-server"              # Debian package nats-server
log = logging.getLogger(__name__)


class BrokerError(FeedError):
    """The broker cannot be reached, or refused to store a message (exit 4)."""


def report_subject(block: str) -> str:
    return f"rlstm.reports.{block}"


def _loopback(url: str) -> bool:
    host = urlsplit(url if "://" in url else f"nats://{url}").hostname or "localhost"
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


SCHEMES = ("nats", "tls", "ws", "wss")


def check_url(url: str) -> None:
    """A ConfigError in one line naming what is wrong with a broker URL (its scheme, host or port), before any
    connection is tried (the client's own message names neither)."""
    parts = urlsplit(url if "://" in url else f"nats://{url}")
    if parts.scheme not in SCHEMES:
        raise ConfigError(f"--broker {url}: the scheme must be one of {', '.join(s + '://' for s in SCHEMES)}, "
                          f"not {parts.scheme}://")
    try:
        port = parts.port
    except ValueError:
        port = -1
    if port is not None and not 0 < port < 65536:
        raise ConfigError(f"--broker {url}: the port must be a number from 1 to 65535")
    if not parts.hostname:
        raise ConfigError(f"--broker {url}: no host")


def credentials(token: str | None = None, user: str | None = None, password: str | None = None,
                tls_ca: str | None = None) -> dict:
    """The connection's credentials, from the options or the environment (``NATS_TOKEN``, ``NATS_USER``,
    ``NATS_PASSWORD``); a ``tls_ca`` file that is not there is a ConfigError naming it."""
    if tls_ca is not None and not Path(tls_ca).is_file():
        raise ConfigError(f"--tls-ca {tls_ca}: " + ("not a file" if Path(tls_ca).exists() else "no such file"))
    out = {"token": token or os.environ.get("NATS_TOKEN"), "user": user or os.environ.get("NATS_USER"),
           "password": password or os.environ.get("NATS_PASSWORD"), "tls_ca": tls_ca}
    return {k: v for k, v in out.items() if v}


async def connect(url: str, name: str, token: str | None = None, user: str | None = None,
                  password: str | None = None, tls_ca: str | None = None):
    """A NATS connection to ``url``; without credentials only a broker on the loopback is accepted."""
    if not (token or user) and not _loopback(url):
        raise ConfigError(f"the broker {url} is not on the loopback: give --token or --user/--password (or "
                          "NATS_TOKEN / NATS_USER, NATS_PASSWORD), and use tls:// across machines")
    try:
        import nats
        from nats.errors import NoServersError
    except ImportError:
        raise ConfigError("the NATS client is not installed: pip install -r requirements.txt (nats-py)") from None
    options = {"name": name, "connect_timeout": 5, "max_reconnect_attempts": 10, "allow_reconnect": True}
    if token:
        options["token"] = token
    if user:
        options["user"], options["password"] = user, password
    if url.startswith("tls://"):
        options["tls"] = ssl.create_default_context(cafile=tls_ca)
    await _probe(url, options)
    try:
        return await nats.connect(url, **options, error_cb=_log_error)
    except (TimeoutError, NoServersError, OSError) as exc:
        raise BrokerError(f"broker {url}: cannot connect ({type(exc).__name__}: {exc})") from None


async def _log_error(exc: Exception) -> None:
    """The client's errors while connected (it reconnects by itself): one line each, no traceback."""
    log.warning("broker: %s: %s", type(exc).__name__, exc)


async def _probe(url: str, options: dict, wait_s: float = 10.0) -> None:
    """One attempt, no retries: a broker that refuses these credentials or is not there is one line at once
    (the client's own retries would take ~20 s and print a traceback for each)."""
    import asyncio

    import nats

    seen: list = []

    async def quiet(exc):
        seen.append(exc)

    try:
        once = {**options, "allow_reconnect": False, "max_reconnect_attempts": 0, "error_cb": quiet}
        nc = await asyncio.wait_for(nats.connect(url, **once), wait_s)
    except TimeoutError:
        why = f"{type(seen[-1]).__name__}: {seen[-1]}" if seen else "no answer"
        raise BrokerError(f"broker {url}: cannot connect ({why}, for {wait_s:.0f} s)") from None
    except Exception as exc:                     # nats-py raises its own Error, OSError or NoServersError
        if "authorization" in str(exc).lower():
            raise BrokerError(f"broker {url}: refused this process's credentials (Authorization Violation): give "
                              "the deployment's --token (or NATS_TOKEN) or --user/--password") from None
        raise BrokerError(f"broker {url}: cannot connect ({type(exc).__name__}: {exc})") from None
    await nc.close()


async def snapshots(js):
    """The object store of the nodes' snapshots (made if it does not exist)."""
    from nats.js.errors import BucketNotFoundError

    try:
        return await js.object_store(SNAPSHOTS)
    except BucketNotFoundError:
        return await js.create_object_store(SNAPSHOTS)


async def ensure_streams(js) -> None:
    """Create the two streams if they do not exist (an existing one is left as it is)."""
    from nats.js.api import StorageType, StreamConfig
    from nats.js.errors import NotFoundError

    for name, subjects in ((REPORTS, ["rlstm.reports.>"]), (ALERTS, ["rlstm.alerts.>"])):
        try:
            await js.stream_info(name)
        except NotFoundError:
            await js.add_stream(StreamConfig(name=name, subjects=subjects, storage=StorageType.FILE,
                                             duplicate_window=DUPLICATE_WINDOW_S, max_age=RETAIN_S))


def consumer_config(durable: str | None, ack: bool = True, start: int = 1, max_pending: int = 1024):
    """A pull consumer's settings: ``durable`` (None: ephemeral), explicit acks or none, from stream
    sequence ``start``, at most ``max_pending`` messages delivered and not acknowledged (-1: no limit)."""
    from nats.js.api import AckPolicy, ConsumerConfig, DeliverPolicy

    by_seq = start > 1
    return ConsumerConfig(durable_name=durable, ack_policy=AckPolicy.EXPLICIT if ack else AckPolicy.NONE,
                          deliver_policy=DeliverPolicy.BY_START_SEQUENCE if by_seq else DeliverPolicy.ALL,
                          opt_start_seq=start if by_seq else None, ack_wait=30.0, max_ack_pending=max_pending,
                          inactive_threshold=None if durable else 60.0)


async def ack_floor(js, durable: str, stream: str = REPORTS) -> int:
    """The last stream sequence the consumer ``durable`` acknowledged with all before it (0: none, or no
    such consumer yet)."""
    from nats.js.errors import NotFoundError

    try:
        info = await js.consumer_info(stream, durable)
    except NotFoundError:
        return 0
    return int(info.ack_floor.stream_seq or 0)


async def durable(js, subject: str, name: str, start: int, stream: str = REPORTS, max_pending: int = 1024):
    """The durable pull consumer ``name`` on ``subject``, made afresh from stream sequence ``start`` (what a
    restarted reader has not acknowledged is delivered at once, not after the acknowledgement wait). Take its
    :func:`lease` first: a second reader would split the messages."""
    from nats.js.errors import NotFoundError

    with contextlib.suppress(NotFoundError):
        await js.delete_consumer(stream, name)
    return await js.pull_subscribe(subject, durable=name, stream=stream,
                                   config=consumer_config(name, True, start, max_pending))


LEASES, LEASE_S = "rlstm_leases", 1.0     # the readers' leases: renewed every LEASE_S seconds while they read


class Lease:
    """The one reader of a durable consumer (a node of one block, the alerts consumer): a key in the broker's
    key-value bucket :data:`LEASES` that its holder renews every :data:`LEASE_S` seconds. A reader that finds the
    key renewed by another while it waits 2.5 leases is refused (a ConfigError: two readers would split the
    messages, each writing half of what one service would); a key left by a reader that died is taken over."""

    def __init__(self, kv, name: str, me: bytes, revision: int):
        self.kv, self.name, self.me, self.revision = kv, name, me, revision
        self.task = asyncio.create_task(self._renew())

    @classmethod
    async def take(cls, js, name: str, what: str) -> Lease:
        import secrets

        from nats.js.errors import BucketNotFoundError, KeyDeletedError, KeyNotFoundError, KeyWrongLastSequenceError

        try:
            kv = await js.key_value(LEASES)
        except BucketNotFoundError:
            kv = await js.create_key_value(bucket=LEASES, history=1)
        me = secrets.token_hex(8).encode()
        try:
            return cls(kv, name, me, await kv.create(name, me))
        except KeyWrongLastSequenceError:
            pass
        try:
            seen = (await kv.get(name)).revision
        except (KeyNotFoundError, KeyDeletedError):              # released in the meantime
            return cls(kv, name, me, await kv.create(name, me))
        await asyncio.sleep(2.5 * LEASE_S)
        try:
            return cls(kv, name, me, await kv.update(name, me, last=seen))   # not renewed: its holder is gone
        except KeyWrongLastSequenceError:
            raise ConfigError(f"another {what} is running (its lease {name!r} in the broker is renewed): one per "
                              "deployment, or two would each write part of the alerts") from None

    async def _renew(self) -> None:
        from nats.js.errors import KeyWrongLastSequenceError

        while True:
            await asyncio.sleep(LEASE_S)
            try:
                self.revision = await self.kv.update(self.name, self.me, last=self.revision)
            except KeyWrongLastSequenceError:
                log.error("the lease %r was taken by another reader after this one stalled: stop one of them",
                          self.name)
                return
            except Exception as exc:                 # the broker away for a moment: the next renewal retries
                log.debug("lease %r not renewed: %s", self.name, exc)

    async def release(self) -> None:
        self.task.cancel()
        with contextlib.suppress(Exception):
            await self.kv.delete(self.name, last=self.revision)


def server_path() -> str | None:
    return shutil.which(SERVER) or next((p for p in ("/usr/sbin/nats-server", "/usr/bin/nats-server")
                                         if os.access(p, os.X_OK)), None)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# what each role of a deployment may not publish: the router no alerts, a node no reports, the alerts consumer
# neither (nor snapshots); nobody deletes or purges the two streams
_KEEP = [f"$JS.API.STREAM.{verb}.{s}" for verb in ("DELETE", "PURGE", "UPDATE") for s in (REPORTS, ALERTS)] + \
    [f"$JS.API.STREAM.MSG.DELETE.{s}" for s in (REPORTS, ALERTS)]
ROLE_DENY = {"router": ["rlstm.alerts.>", f"$O.{SNAPSHOTS}.>", *_KEEP],
             "node": ["rlstm.reports.>", *_KEEP],
             "alerts": ["rlstm.reports.>", "rlstm.alerts.>", f"$O.{SNAPSHOTS}.>", *_KEEP]}


def authorization(token: str | None = None, users: dict | None = None) -> str:
    """The server configuration's ``authorization`` block: one token, or a user per role with its denials."""
    if users is None:
        return f'authorization {{ token: "{token}" }}\n'
    rows = [f'    {{ user: "{role}", password: "{password}", permissions: {{ publish: {{ deny: '
            f'{json.dumps(ROLE_DENY[role])} }} }} }}' for role, password in users.items()]
    return "authorization {\n  users = [\n" + "\n".join(rows) + "\n  ]\n}\n"


@contextlib.contextmanager
def local_server(store: Path | None = None, port: int | None = None, log_file: Path | None = None,
                 token: str | None = None, users: dict | None = None):
    """A ``nats-server -js`` on the loopback (a free port; a temporary store unless ``store``); its URL. With
    ``token`` the server takes only clients that give it; with ``users`` (``{role: password}``, roles of
    :data:`ROLE_DENY`) only those users, each allowed to publish what its role writes. Either is written to a
    configuration file only this user can read, not put on the server's command line."""
    path = server_path()
    if path is None:
        raise ConfigError(f"{SERVER} is not installed (Debian: apt-get install {SERVER})")
    port = port or free_port()
    with contextlib.ExitStack() as stack:
        store = store or Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="rlstm-nats-")))
        out = open(log_file, "ab") if log_file else subprocess.DEVNULL
        conf = []
        if token is not None or users is not None:
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="rlstm-nats-conf-")))
            conf_file = folder / "server.conf"
            fd = os.open(conf_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(authorization(token, users))
            conf = ["-c", str(conf_file)]
        proc = subprocess.Popen([path, *conf, "-js", "-sd", str(store), "-a", "127.0.0.1", "-p", str(port)],
                                stdout=out, stderr=out)
        stack.callback(_stop, proc)
        deadline = time.monotonic() + 10
        while True:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.2):
                break
            if proc.poll() is not None or time.monotonic() > deadline:
                raise BrokerError(f"{SERVER} did not start on port {port} (exit {proc.poll()})")
            time.sleep(0.05)
        yield f"nats://127.0.0.1:{port}"


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


__all__ = ["ALERTS", "ALERT_SUBJECT", "DONE_SUBJECT", "PROGRESS_SUBJECT", "REPORTS", "ROLE_DENY", "SNAPSHOTS",
           "BrokerError", "Lease", "ack_floor", "authorization", "check_url", "connect", "consumer_config",
           "credentials", "durable", "ensure_streams", "free_port", "local_server", "report_subject", "server_path",
           "snapshots"]
