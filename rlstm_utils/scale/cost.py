"""Measured cost of a partitioned run and the cluster size an archive would need at that cost."""
from __future__ import annotations

import math

ARCHIVES = (1_000, 10_000, 100_000)     # flights: what the printed estimate sizes (a month of one country ~ 10^4)
TARGET_HOURS = 1.0


def measure(stats: list[dict], wall_s: float, workers: int) -> dict:
    """Totals over the partitions' ``stats`` (from :func:`rlstm_utils.scale.task.evaluate_partition`)
    and a run that took ``wall_s`` on ``workers`` single-threaded workers."""
    flights = sum(s["flights"] for s in stats)
    reports = sum(s["reports"] for s in stats)
    task_s = sum(s["seconds"] for s in stats)
    iters = sum(s["model_iterations"] for s in stats)
    per = sorted(s["seconds"] for s in stats)
    return dict(
        partitions=len(stats), flights=flights, reports=reports, windows=sum(s["windows"] for s in stats),
        workers=workers, wall_s=round(wall_s, 3), task_s=round(task_s, 3),
        partition_s=(dict(min=round(per[0], 3), median=round(per[len(per) // 2], 3), max=round(per[-1], 3))
                     if per else {}),
        model_iterations=iters,
        model_iterations_per_s=round(iters / wall_s, 1) if wall_s > 0 else None,
        worker_s_per_flight=round(task_s / flights, 4) if flights else None,
        flights_per_s=round(flights / wall_s, 3) if wall_s > 0 else None,
        efficiency=round(task_s / (wall_s * workers), 3) if wall_s > 0 and workers else None,
    )


def workers_needed(cost: dict, flights: int, hours: float = TARGET_HOURS) -> int | None:
    """Single-threaded workers to evaluate ``flights`` flights in ``hours``, at the measured
    worker-seconds per flight (same settings, flights of the same length), with the measured
    efficiency (scheduling, reading, the slowest partition last)."""
    per = cost.get("worker_s_per_flight")
    if not per:
        return None
    eff = min(1.0, cost.get("efficiency") or 1.0)
    return max(1, math.ceil(flights * per / (hours * 3600.0 * max(eff, 0.05))))


def estimate(cost: dict, archives=ARCHIVES, hours: float = TARGET_HOURS) -> list[dict]:
    """:func:`workers_needed` for each archive size: the table ``evaluate`` prints and records."""
    return [dict(flights=a, hours=hours, workers=workers_needed(cost, a, hours)) for a in archives]


def lines(cost: dict, table: list[dict]) -> list[str]:
    """What ``evaluate`` prints at the end of a partitioned run."""
    out = [f"{cost['partitions']} partitions, {cost['flights']} flights on {cost['workers']} worker(s) in "
           f"{cost['wall_s']:.1f} s ({cost['task_s']:.1f} worker-s, efficiency {cost['efficiency']}); "
           f"{cost['model_iterations']:,} model-iterations, {cost['model_iterations_per_s'] or 0:,.0f} per s; "
           f"{cost['worker_s_per_flight']} worker-s per flight"]
    out += [f"  to evaluate {r['flights']:,} flights like these in {r['hours']:g} h: about {r['workers']} worker(s)"
            for r in table if r["workers"]]
    return out
