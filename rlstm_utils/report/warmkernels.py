"""Notebook kernels forked from a warm process, for the report.

Every chapter runs in a fresh Jupyter kernel, and every fresh kernel spends ~6 s starting Python and
ipykernel and importing torch, pandas, matplotlib and this package before its first cell does any
work: 13 kernels, over a minute of a report. A :class:`Zygote` is a process (``python -m
rlstm_utils.report.warmkernels``) that imports those once and then forks one kernel per request; a forked
kernel starts with the modules already in memory, and is otherwise the kernel papermill would have
started: ``ipykernel`` on the connection file, the environment and the working directory
jupyter_client gives it.

:class:`WarmKernelManager` is jupyter_client's ``AsyncKernelManager`` with its documented hook for
launching kernels differently (``_async_launch_kernel``) pointed at a zygote; papermill takes it as
``kernel_manager_class``. The kernel is still managed through its provisioner (interrupt, shutdown,
kill), with :class:`ForkedProcess` in place of a ``Popen``.

Forking is only safe from a process that runs no other Python thread and has not started OpenMP:
the zygote imports modules and nothing else, and refuses to fork (the report then starts kernels as
usual, with a warning) if an import started a Python thread. The C helper threads that numpy's
OpenBLAS and pyarrow's jemalloc start on import handle a fork themselves (they register fork
handlers, as ``multiprocessing``'s fork start method needs). ``RLSTM_WARM_KERNELS=0`` turns it off.
"""
from __future__ import annotations

import contextlib
import importlib
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time

from jupyter_client.manager import AsyncKernelManager

log = logging.getLogger(__name__)

# what every chapter imports (the slow part of a kernel's start); rlstm_utils' modules pull in the rest
PRELOAD = ("numpy", "pandas", "torch", "matplotlib.pyplot", "IPython.display", "ipykernel.kernelapp",
           "rlstm_utils.report.artefacts", "rlstm_utils.studies.evaluate", "rlstm_utils.report.plots",
           "rlstm_utils.learning.training", "rlstm_utils.learning.online", "rlstm_utils.studies.beyond",
           "rlstm_utils.core.validate", "rlstm_utils.encounters.scenario_study")
READY = "@ready"


def enabled() -> bool:
    return os.environ.get("RLSTM_WARM_KERNELS", "1") != "0" and hasattr(os, "fork")


class Zygote:
    """The warm process: :meth:`spawn` forks a kernel from it and returns the kernel's pid."""

    def __init__(self, env: dict | None = None):
        self.proc = subprocess.Popen([sys.executable, "-m", "rlstm_utils.report.warmkernels"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=env)
        line = self.proc.stdout.readline().strip()
        if line != READY:
            self.close()
            raise RuntimeError(f"warm kernel process did not start: {line or 'no answer'}")

    def spawn(self, argv: list, cwd: str, env: dict) -> int:
        self.proc.stdin.write(json.dumps({"argv": argv, "cwd": cwd, "env": env}) + "\n")
        self.proc.stdin.flush()
        reply = json.loads(self.proc.stdout.readline() or "{}")
        if "pid" not in reply:
            raise RuntimeError(f"warm kernel process could not fork a kernel: {reply.get('error', 'no answer')}")
        return int(reply["pid"])

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()             # its request loop ends
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class ForkedProcess:
    """What a provisioner needs of a ``Popen``, for a kernel that is the zygote's child (the zygote reaps
    it, so its exit status is not known here: 0 once it is gone)."""

    stdin = stdout = stderr = None

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode = None

    def poll(self):
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            self.returncode = 0
        return self.returncode

    def wait(self, timeout: float | None = None):
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(f"kernel {self.pid}", timeout)
            time.sleep(0.02)
        return self.returncode

    def send_signal(self, signum: int) -> None:
        try:
            os.kill(self.pid, signum)
        except ProcessLookupError:
            pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class WarmKernelManager(AsyncKernelManager):
    """``AsyncKernelManager`` whose kernels are forked from ``WarmKernelManager.zygote`` when one is set."""

    zygote: Zygote | None = None
    forked = False                          # this manager's kernel came from the zygote

    async def _async_launch_kernel(self, kernel_cmd: list, **kw) -> None:
        zygote = WarmKernelManager.zygote
        if zygote is None or not _is_this_ipykernel(kernel_cmd):
            return await super()._async_launch_kernel(kernel_cmd, **kw)
        # kernel_cmd: python -m ipykernel_launcher -f <connection file> [extra arguments]
        argv = kernel_cmd[kernel_cmd.index("-f"):]
        try:
            pid = zygote.spawn(argv, str(kw.get("cwd") or os.getcwd()), dict(kw.get("env") or os.environ))
        except (OSError, RuntimeError, ValueError) as exc:
            log.warning("starting this kernel as usual: %s", exc)
            return await super()._async_launch_kernel(kernel_cmd, **kw)
        prov = self.provisioner
        prov.process, prov.pid, prov.pgid = ForkedProcess(pid), pid, None
        prov.cwd = kw.get("cwd") or os.getcwd()
        self.forked = True
        self._reconcile_connection_info(prov.connection_info)

    async def _async_interrupt_kernel(self) -> None:
        # jupyter_client interrupts every kernel before asking it to shut down; a forked kernel starts
        # fast enough to still be answering papermill's last messages then, and logs the SIGINT as an
        # ERROR. After the last cell nothing runs, and a kernel that does not stop is killed anyway.
        if not (self.forked and self.shutting_down):
            await super()._async_interrupt_kernel()


def _is_this_ipykernel(cmd: list) -> bool:
    """``cmd`` starts ipykernel in this interpreter (what the zygote can fork), not another kernel:
    ``python [-X...] -m ipykernel_launcher -f <file> ...`` (ipykernel's spec adds -Xfrozen_modules=off,
    which only matters to debuggers)."""
    exe = shutil.which(cmd[0]) if cmd else None
    if exe is None or os.path.realpath(exe) != os.path.realpath(sys.executable) or "-m" not in cmd:
        return False
    m = cmd.index("-m")
    return (all(a.startswith("-X") for a in cmd[1:m]) and cmd[m + 1:m + 2] == ["ipykernel_launcher"]
            and "-f" in cmd[m:])


@contextlib.contextmanager
def warm_kernels():
    """Kernels forked from a :class:`Zygote` while the block runs (``WarmKernelManager.zygote``); as
    usual when it is turned off or cannot start (with a warning)."""
    zygote = None
    if enabled():
        try:
            zygote = Zygote()
        except (OSError, RuntimeError) as exc:
            log.warning("notebook kernels start as usual: %s", exc)
    WarmKernelManager.zygote = zygote
    try:
        yield zygote
    finally:
        WarmKernelManager.zygote = None
        if zygote is not None:
            zygote.close()


def _kernel(request: dict) -> None:
    """In the forked child: become the kernel ipykernel_launcher would have started, then exit."""
    code = 1
    try:
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)      # the kernel waits for its own subprocesses
        devnull = os.open(os.devnull, os.O_RDWR)
        os.dup2(devnull, 0)                                # not the zygote's request pipe
        os.dup2(2, 1)                                      # nor its reply pipe: ipykernel captures both
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        sys.path[0] = request["cwd"]                       # as `python -m ipykernel_launcher` run there
        # parent_handle: the zygote, as JPY_PARENT_PID names the launcher of a usual kernel (quiet banner,
        # and the kernel exits if its parent goes)
        sys.argv = ["ipykernel_launcher", *request["argv"], f"--IPKernelApp.parent_handle={os.getppid()}"]
        from ipykernel import kernelapp

        kernelapp.launch_new_instance()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:                                  # noqa: BLE001  (reported, then the child exits)
        import traceback

        traceback.print_exc()
    finally:
        os._exit(code)


def main() -> int:
    """The zygote: import PRELOAD, answer READY, then fork a kernel for each JSON request on stdin."""
    os.environ.setdefault("MPLBACKEND", "module://matplotlib_inline.backend_inline")   # ipykernel's choice
    for name in PRELOAD:
        importlib.import_module(name)
    import threading

    if threading.active_count() != 1:
        print(f"importing started Python threads ({[t.name for t in threading.enumerate()]}): forking is unsafe",
              flush=True)
        return 1
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)          # kernels are reaped as they exit
    print(READY, flush=True)
    try:
        for line in sys.stdin:
            request = json.loads(line)
            try:
                pid = os.fork()
            except OSError as exc:
                print(json.dumps({"error": str(exc)}), flush=True)
                continue
            if pid == 0:
                _kernel(request)
            print(json.dumps({"pid": pid}), flush=True)
    except KeyboardInterrupt:                              # Ctrl-C on the report reaches its whole group
        return 130
    return 0


__all__ = ["ForkedProcess", "WarmKernelManager", "Zygote", "enabled", "warm_kernels"]

if __name__ == "__main__":
    sys.exit(main())
