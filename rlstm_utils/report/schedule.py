"""The report's notebooks as tasks on a few worker processes, longest remaining work first.

A dataset's chapters run in order (each reads what the one before wrote), but the two datasets,
the default learned model that chapters 7 and 8 need (``warm``) and those two chapters, which read
nothing the others write, are independent, so
one chain per process leaves a core idle while the longer chain finishes. :func:`plan` makes the
tasks and their dependencies; :func:`run` keeps ``jobs`` workers busy, each time starting the ready
task of highest priority. The priorities are those of the best list schedule :func:`order` finds
when it simulates the tasks with their costs, each off by up to 30 %: the critical path (a task's cost
plus the longest chain waiting for it), or one of a few hundred seeded random orders that finishes
sooner on average. Costs are the
seconds each task took in the previous report in the same folder (its manifest), else
:data:`COST`, measured once on a 2-core machine; only the order depends on them.

A worker is ``python -m rlstm_utils.report.build --serve ...``: it reads one task per line (JSON) on
stdin, runs it (papermill, then the HTML export) and answers one line ``@result {...}`` on stdout,
so the imports (papermill, nbconvert, torch) are paid once per worker, not once per notebook. The
first failure stops every worker.
"""
from __future__ import annotations

import json
import os
import queue
import random
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, field

from ..core.errors import ReportError

RESULT = "@result "
WARM = ("warm", "")                # the default learned model of chapter 7 (report.warm_default_model)
COST = {"01_data_cleaning": 20, "02_normalisation": 10, "03_baselines": 48, "04_rlstm": 60,
        "05_error_analysis": 50, "06_beyond": 90, "07_surveillance": 110, "08_alerts": 120,
        "warm": 60, "solutions": 15}
SOLUTIONS = "solutions"            # a chapter's worked solutions: (SOLUTIONS, chapter), after that chapter


@dataclass
class Task:
    """One notebook of one dataset, ``(dataset, chapter)``, or :data:`WARM`; ``after``: the tasks it waits
    for; ``cost``: its expected seconds."""
    key: tuple
    cost: float
    after: list = field(default_factory=list)


def costs_from(manifest: dict) -> dict:
    """{task key: seconds} as a report's manifest recorded them (``wall_s``, ``warm_default_model_s``)."""
    out = {(ds, name): float(s) for ds, chapters in manifest.get("wall_s", {}).items() for name, s in chapters.items()}
    for s in manifest.get("warm_default_model_s", {}).values():
        out[WARM] = float(s)
    for name, s in manifest.get("solutions_s", {}).items():
        out[SOLUTIONS, name] = float(s)
    return out


def plan(chapters_of: dict, warm_for=None, costs: dict | None = None, solutions: dict | None = None) -> dict:
    """The tasks of a report: ``chapters_of`` {dataset: its chapters in order}; ``warm_for``: the chapter
    or chapters (e.g. ``("07_surveillance", "08_alerts")``) that read none of their dataset's other chapters
    and wait for :data:`WARM` only, or None; ``costs``: {key: seconds} known from an earlier run
    (:func:`costs_from`), else :data:`COST`; ``solutions``: {chapter: dataset} whose worked solutions run, each
    after that chapter of that dataset (when it runs). Returns {key: Task}."""
    costs = costs or {}
    warm_for = {warm_for} if isinstance(warm_for, str) else set(warm_for or ())

    def cost(key):
        return costs.get(key, COST.get(SOLUTIONS if key[0] == SOLUTIONS else key[1] or key[0], 30.0))

    tasks = {}
    if any(name in warm_for for chs in chapters_of.values() for name in chs):
        tasks[WARM] = Task(WARM, cost(WARM))
    for ds, chapters in chapters_of.items():
        before = None
        for name in chapters:
            t = tasks[ds, name] = Task((ds, name), cost((ds, name)))
            if name in warm_for:
                t.after.append(WARM)        # needs only the model: the dataset's other chapters do not feed it
            elif before is not None:
                t.after.append(before)
            before = (ds, name)
    for name, ds in (solutions or {}).items():
        key = (SOLUTIONS, name)
        tasks[key] = Task(key, cost(key), [(ds, name)] if (ds, name) in tasks else [])
    return tasks


def priorities(tasks: dict) -> dict:
    """{key: its cost plus the longest chain of tasks that wait for it}."""
    waiting = {k: [t.key for t in tasks.values() if k in t.after] for k in tasks}
    memo = {}

    def rank(k):
        if k not in memo:
            memo[k] = tasks[k].cost + max((rank(w) for w in waiting[k]), default=0.0)
        return memo[k]

    return {k: rank(k) for k in tasks}


def simulate(tasks: dict, priority: dict, jobs: int) -> float:
    """When the last task ends if every task takes its cost and :func:`run` dispatches by ``priority``."""
    pending, done, running, now = dict(tasks), set(), [], 0.0
    while pending or running:
        while len(running) < jobs:
            ready = [t for t in pending.values() if all(a in done for a in t.after)]
            if not ready:
                break
            t = max(ready, key=lambda t: priority[t.key])
            del pending[t.key]
            running.append((now + t.cost, t.key))
        running.sort()
        now, key = running.pop(0)
        done.add(key)
    return now


def order(tasks: dict, jobs: int, tries: int = 300, seed: int = 0, noise: float = 0.3,
          draws: int = 8) -> tuple[dict, float]:
    """``(priority, simulated seconds)``: the critical path's priorities, or the seeded random ones whose
    schedule (:func:`simulate`) finishes first on average over ``draws`` copies of the tasks, each task's cost
    off by a factor drawn in [1 - ``noise``, 1 + ``noise``]. Costs are last run's seconds, and a task's seconds
    move by tens of per cent between runs and hours: an order fitted to the exact costs packs the last tasks
    tightly and is the first to leave a core idle when they change (replayed with the seconds a fresh clone's
    report then took, such an order ran 692 s where two busy workers need 624 s; this one 626 s,
    ``tests/test_schedule.py``). The seconds are those of the chosen order on the costs as given."""
    rng = random.Random(seed)
    copies = [{k: Task(t.key, t.cost * rng.uniform(1 - noise, 1 + noise), t.after) for k, t in tasks.items()}
              for _ in range(draws)]

    def expected(priority):
        return sum(simulate(c, priority, jobs) for c in copies) / draws

    best = priorities(tasks)
    best_s = expected(best)
    for _ in range(tries):
        p = {k: rng.random() for k in tasks}
        s = expected(p)
        if s < best_s - 1e-9:
            best, best_s = p, s
    return best, simulate(tasks, best, jobs)


class _Worker:
    """One ``--serve`` process; a thread passes its ``@result`` lines to ``results`` and echoes the rest."""

    def __init__(self, cmd, env, results: queue.Queue):
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1,
                                     env=env, start_new_session=True)
        self.task = None
        threading.Thread(target=self._read, args=(results,), daemon=True).start()

    def _read(self, results):
        for line in self.proc.stdout:
            if line.startswith(RESULT):
                results.put((self, json.loads(line[len(RESULT):])))
            else:
                sys.stdout.write(line)
                sys.stdout.flush()
        results.put((self, {"error": f"a report worker exited with {self.proc.wait()}"}))

    def send(self, task: Task):
        self.task = task
        self.proc.stdin.write(json.dumps(list(task.key)) + "\n")
        self.proc.stdin.flush()

    def stop(self, kill: bool = False):
        try:
            if kill:
                os.killpg(self.proc.pid, signal.SIGTERM)
            else:
                self.proc.stdin.close()
        except (OSError, ProcessLookupError):
            pass


def run(tasks: dict, cmd: list, jobs: int, env: dict | None = None) -> dict:
    """Run every task on ``jobs`` workers started with ``cmd``; returns {key: the worker's result}.
    Raises :class:`ReportError` with the first failure (the other workers are stopped)."""
    rank, _ = order(tasks, jobs)
    pending, done, results = dict(tasks), {}, queue.Queue()
    workers = [_Worker(cmd, env, results) for _ in range(max(1, min(jobs, len(tasks))))]
    try:
        while pending or any(w.task for w in workers):
            for w in workers:
                ready = [t for t in pending.values() if all(a in done for a in t.after)]
                if w.task is None and ready:
                    task = max(ready, key=lambda t: rank[t.key])
                    del pending[task.key]
                    w.send(task)
            worker, result = results.get()
            if "error" in result:
                raise ReportError(result["error"])
            done[worker.task.key] = result
            worker.task = None
    finally:
        for w in workers:
            w.stop(kill=bool(pending) or any(w.task for w in workers))
        for w in workers:
            try:
                w.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                w.stop(kill=True)
    return done


__all__ = ["COST", "RESULT", "SOLUTIONS", "WARM", "Task", "costs_from", "order", "plan", "priorities", "run",
           "simulate"]
