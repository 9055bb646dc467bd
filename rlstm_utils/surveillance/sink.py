"""Where alert records go: JSON lines, each written whole and flushed the moment it is raised.

:class:`AlertFile` is the default sink of ``follow --alerts FILE``:

* **append, never truncate** -- a new run adds its lines after the last run's, so a run that fails at
  start, or a second run by mistake, never empties a file an operator relies on; the records carry
  ids unique across runs (the pair and the opening time, :mod:`.conflicts`);
* **one write per line** -- each record goes out as a single ``os.write`` on a file opened with
  ``O_APPEND``: a reader in another process sees whole lines as soon as they are raised, never half
  a line (nothing waits in a buffer);
* **one writer** -- an exclusive ``flock`` on the file; a second ``follow`` on the same file is
  refused with one line naming it;
* **reopen** -- :meth:`reopen` (``follow`` calls it on SIGHUP) closes and opens the path again, for
  log rotation (``logrotate``'s ``create`` or a ``mv`` then ``kill -HUP``);
* an output that fails (full disk, I/O error) is an :class:`~rlstm_utils.core.errors.OutputError`
  naming the file; the lines already written stay whole.

:class:`StreamSink` writes to an open text stream (``--alerts -``: stdout), flushed per line.
Any object with ``write_record(dict)`` and ``close()`` can stand in for either (a message queue, a
database): :class:`~.service.Service` calls nothing else.
"""
from __future__ import annotations

import errno
import fcntl
import json
import logging
import os
import stat
import sys
import tempfile
from pathlib import Path
from typing import TextIO

from ..core.errors import OutputError

log = logging.getLogger(__name__)


def encode(record: dict) -> bytes:
    return (json.dumps(record) + "\n").encode()


class AlertFile:
    """JSON lines appended to ``path`` under an exclusive lock (see the module's docstring)."""

    def __init__(self, path):
        self.path = Path(path)
        self.fd: int | None = None
        self.lines = 0
        self.open()

    def open(self) -> None:
        path = self.path
        if path.exists() and not (path.is_file() or stat.S_ISFIFO(path.stat().st_mode)):
            raise OutputError(f"--alerts {path}: not a regular file")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NONBLOCK, 0o644)
        except OSError as exc:
            if exc.errno == errno.ENXIO:          # a FIFO with no reader yet
                raise OutputError(f"--alerts {path}: a FIFO with no reader; start the reader first") from None
            raise OutputError(f"--alerts {path}: cannot be opened ({exc.strerror})") from None
        os.set_blocking(fd, True)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise OutputError(f"--alerts {path}: another run is writing it (its lock is held); "
                              "stop that run or give --alerts another file") from None
        self.fd = fd

    def write_record(self, record: dict) -> None:
        data = encode(record)
        st = os.fstat(self.fd)
        if stat.S_ISREG(st.st_mode) and st.st_nlink == 0:   # removed (its folder too, maybe): never write
            log.warning("--alerts %s was removed while this run wrote it: making it again", self.path)
            self.reopen()                                   # into a file no one can see
            st = os.fstat(self.fd)
        regular, start = stat.S_ISREG(st.st_mode), st.st_size
        try:
            while data:                          # one write on a regular file; a pipe may take it in parts
                n = os.write(self.fd, data)
                data = data[n:]
        except OSError as exc:
            if regular:                          # a full disk took part of the line: cut it off again, so
                try:                             # the file ends in whole lines and a next run appends cleanly
                    os.ftruncate(self.fd, start)
                except OSError:
                    pass
            raise OutputError(f"--alerts {self.path}: cannot write an alert ({exc.strerror}); "
                              f"{self.lines} lines written whole before it") from None
        self.lines += 1

    def reopen(self) -> None:
        """Close and open the path again (after a rotation the path names a new file)."""
        self.close()
        self.open()

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)                    # also releases the lock
            self.fd = None


def status_target(path: Path) -> Path:
    """Where ``--status`` may be written: through a symlink to its target (the link stays), never over a
    device, a FIFO or a folder, nor over a file another run holds (its alerts file): an OutputError."""
    target = Path(os.path.realpath(path))
    if target.exists():
        if not target.is_file():
            raise OutputError(f"--status {path}: not a regular file")
        try:
            with open(target, "rb") as f:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputError(f"--status {path}: another run is writing it (its lock is held)") from None
        except OSError:
            pass                                 # unreadable: the write itself will say why
    return target


def quiet_stdout(exc: OSError) -> None:
    """After ``exc`` on stdout: if its reader went away (EPIPE), point it at /dev/null, so that what is left
    in its buffer is not written again at exit (Python's "Exception ignored ... BrokenPipeError")."""
    if exc.errno != errno.EPIPE:
        return
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError):
        pass


def check_writable(target: Path, option: str) -> None:
    """A file can be made in ``target``'s folder (made if missing): an OutputError at start, not after a
    run of days (a read-only or full file system, a folder of another user)."""
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".check")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{option} {target}: cannot be written ({exc.strerror or exc})") from None


def read_records(path) -> list[dict]:
    """The probe's alert records of an alerts file, in order: its operators' acknowledgements (``"state": "ack"``,
    schema 2) skipped -- they are events about an alert, not states of it. Every reader of alerts files reads
    through this (the alert classes, the operating points, ``nodes --check``, a consumer restarting)."""
    out = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            if line.strip():
                record = json.loads(line)
                if not (isinstance(record, dict) and record.get("state") == "ack"):
                    out.append(record)
    return out


class StreamSink:
    """JSON lines to an open text stream (stdout), flushed per line."""

    def __init__(self, stream: TextIO):
        self.stream = stream
        self.lines = 0

    def write_record(self, record: dict) -> None:
        try:
            self.stream.write(encode(record).decode())
            self.stream.flush()
        except OSError as exc:
            quiet_stdout(exc)
            raise OutputError(f"--alerts -: cannot write an alert ({exc.strerror})") from None
        self.lines += 1

    def reopen(self) -> None:
        pass

    def close(self) -> None:
        try:
            self.stream.flush()
        except OSError:
            pass


__all__ = ["AlertFile", "StreamSink", "check_writable", "encode", "quiet_stdout", "read_records", "status_target"]
