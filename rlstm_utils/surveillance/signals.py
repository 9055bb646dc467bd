"""How a running ``follow`` answers signals: stop gracefully, or reopen its files.

* **SIGTERM** (a service manager stopping it) and **SIGINT** (Ctrl-C) stop the service: the open alerts
  are closed with ``"reason": "stopped"``, the final ``--status`` is written, and the exit status is 0
  for SIGTERM (an ordered stop) and 130 for SIGINT (interrupted);
* **SIGHUP** reopens the alerts file and rewrites the status (log rotation), and the service goes on.

A signal never lands in the middle of a message: while the service handles one (:meth:`Signals.critical`)
it is held, and acted on when the message is done; while the service waits for the next message it is
acted on at once (a stop raises :class:`Stop` out of the wait).
"""
from __future__ import annotations

import signal
from contextlib import contextmanager


class Stop(KeyboardInterrupt):
    """The service was asked to stop by signal ``signum``."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class Signals:
    """Installs the handlers for the ``with`` block (the previous ones come back after it); ``on_hup`` is
    called for each SIGHUP."""

    STOP = (signal.SIGTERM, signal.SIGINT)

    def __init__(self, on_hup=None):
        self.on_hup = on_hup
        self.busy = False
        self.pending: list[int] = []
        self._saved: dict = {}

    def __enter__(self):
        for signum in (*self.STOP, signal.SIGHUP):
            self._saved[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc):
        for signum, handler in self._saved.items():
            signal.signal(signum, handler)
        return False

    def _handle(self, signum, frame):
        if self.busy:
            self.pending.append(signum)
        else:
            self._act(signum)

    def _act(self, signum: int) -> None:
        if signum in self.STOP:
            raise Stop(signum)
        if self.on_hup is not None:
            self.on_hup()

    @contextmanager
    def critical(self):
        """Hold signals while one message is handled; act on them after it."""
        self.busy = True
        try:
            yield
        finally:
            self.busy = False
        while self.pending:
            self._act(self.pending.pop(0))


__all__ = ["Signals", "Stop"]
