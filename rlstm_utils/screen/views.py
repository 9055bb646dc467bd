"""What the screen can look at: one ``follow`` service, or the alerts consumer of a ``nodes`` deployment.

A view gives the screen a :meth:`snapshot` (status, tracks, open alerts, the alert records since the last one,
predicted paths) and takes an operator's acknowledgement (:meth:`acknowledge`). Both are called in the thread
that owns what is viewed -- the service's, the consumer's event loop -- never in the server's.
"""
from __future__ import annotations

import time

from . import snapshot

PATHS = 50        # open alerts whose predicted paths a snapshot carries (the most probable; and the selected track)


def _open_record(alert: dict) -> dict:
    from ..surveillance.conflicts import CARRIED, iso

    return {"t": iso(alert["last_emit"]), **{k: alert.get(k) for k in CARRIED}, "id": alert["id"], "state": "open"}


class ServiceView:
    """A running :class:`~rlstm_utils.surveillance.service.Service`: everything, tracks and predictions included."""

    def __init__(self, service):
        self.service, self._seen = service, 0

    def snapshot(self, selected: set) -> dict:
        service, book = self.service, self.service.alerts
        total = sum(book.counts.values())
        new = min(total - self._seen, len(book.written))
        self._seen = total
        top = sorted(book.open.values(), key=lambda a: -(a.get("probability") or 1.0))[:PATHS]
        wanted = {h for a in top for h in (a["a"], a["b"])} | selected
        return {"status": snapshot.status(service), "tracks": snapshot.tracks(service),
                "open": [_open_record(a) for a in book.open.values()],
                "records": list(book.written)[len(book.written) - new:] if new > 0 else [],
                "pred": snapshot.predictions(service, sorted(wanted))}

    def acknowledge(self, ident: str, by: str, wall: float) -> dict | None:
        return self.service.alerts.acknowledge(ident, by, wall)


class ConsumerView:
    """The alerts consumer of a deployment (:class:`rlstm_utils.nodes.alerts.Writer`): every node's alerts and the
    consumer's counts; no tracks (the consumer sees no reports)."""

    def __init__(self, writer):
        self.writer, self._seen, self.open = writer, 0, {}
        self.started = time.perf_counter()

    def snapshot(self, selected: set) -> dict:
        taken = list(self.writer.taken)
        new = taken[len(taken) - min(self.writer.counts["written"] - self._seen, len(taken)):] \
            if self.writer.counts["written"] > self._seen else []
        self._seen = self.writer.counts["written"]
        for r in new:
            if r["state"] == "closed":
                self.open.pop(r["id"], None)
            else:
                self.open[r["id"]] = dict(r, state="open")
        counts = dict(self.writer.counts)
        status = {"feed_time": None, "reports": None, "messages": 0, "reports_per_s": None, "latency_p50_ms": None,
                  "latency_p99_ms": None, "tracks": 0, "alerts_open": len(self.open), "feed_silent": False,
                  "skipped": {k: v for k, v in counts.items() if k != "written"}, "probe": None, "origin": None,
                  "grid_m": None, "consumer": counts}
        return {"status": status, "tracks": snapshot.no_tracks(), "open": list(self.open.values()), "records": new,
                "pred": {}}

    def acknowledge(self, ident: str, by: str, wall: float) -> dict | None:
        from ..surveillance.conflicts import ack_record

        known = self.open.get(ident) or next((r for r in reversed(self.writer.taken) if r["id"] == ident), None)
        if known is None:
            return None
        rec = ack_record(known, by, wall)
        self.writer.sink.write_record(rec)
        self.writer.counts["acknowledged"] += 1
        return rec


def view_of(source):
    """The view of ``source``: a service, or an alerts consumer's writer."""
    return ServiceView(source) if hasattr(source, "tracks") else ConsumerView(source)


__all__ = ["ConsumerView", "ServiceView", "view_of"]
