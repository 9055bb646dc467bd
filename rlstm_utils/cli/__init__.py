"""Command line: ``python -m rlstm_utils COMMAND`` (or ``rlstm COMMAND``).

One module per command, each with ``add_parser(subparsers)`` and ``run(args) -> int``;
:func:`main` registers them in :data:`COMMANDS` order and maps the project's
errors (:mod:`rlstm_utils.core.errors`) to one message on stderr and an exit code:
2 bad data or settings, 3 checkpoints, 4 feed, 5 output, 6 a live feed lost, 1 a failed report, 130 Ctrl-C.
To add a command, write ``cli/<name>.py`` and add its name to :data:`COMMANDS`.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from ..core.errors import RLSTMError

COMMANDS = ("report", "index", "simulate", "evaluate", "sweep", "follow", "sbs", "nodes")

log = logging.getLogger("rlstm_utils")


def parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line, or with ``only`` (a command's name) that command's part alone: a command's
    process imports its own module, not every command's (``nodes local`` starts several processes)."""
    p = argparse.ArgumentParser(prog="python -m rlstm_utils", description=__doc__.splitlines()[0],
                                epilog=f"commands: {', '.join(COMMANDS)}; "
                                       "`python -m rlstm_utils COMMAND --help` for each")
    p.add_argument("-v", "--verbose", action="store_true", help="debug messages on stderr")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for name in COMMANDS if only is None else (only,):
        module = importlib.import_module(f"{__name__}.{name}")
        module.add_parser(sub).set_defaults(fn=module.run)
    return p


def _command(argv) -> str | None:
    """The command ``argv`` names (its first word that is no option), if it is one of :data:`COMMANDS`."""
    words = [a for a in argv if not a.startswith("-")]
    return words[0] if words and words[0] in COMMANDS else None


def on_sigterm(signum, frame):
    """SIGTERM ends a run like Ctrl-C: one message, exit 130, no results that look complete.
    Installed by ``python -m rlstm_utils`` before anything else is imported."""
    raise KeyboardInterrupt


def startup(argv=None) -> None:
    """Signals before the heavy imports of any command: SIGTERM ends a run like Ctrl-C, and a live service
    (``follow``) ignores SIGHUP until it can reopen its files (a log rotation during its start is no kill)."""
    import signal

    signal.signal(signal.SIGTERM, on_sigterm)
    if "follow" in (sys.argv[1:] if argv is None else list(argv))[:2]:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)


def main(argv=None) -> int:
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        args = parser(_command(argv)).parse_args(argv)     # imports the command: a Ctrl-C here is no traceback
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s", stream=sys.stderr)
    log.setLevel(logging.DEBUG if args.verbose else logging.INFO)     # ours at INFO, other libraries' warnings
    try:
        if uses_torch(args):
            import torch

            # the networks are tiny: more torch threads only spin (10x slower on a busy machine);
            # the native kernels have their own threads (RLSTM_THREADS)
            torch.set_num_threads(1)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return run_command(args)


def uses_torch(args) -> bool:
    """Whether the command may load a network: ``follow`` only with ``--learned``; ``index``, ``simulate``, ``sbs``
    and ``nodes`` never (they start ~2.5 s sooner without importing torch)."""
    if args.cmd == "follow":
        return getattr(args, "learned", None) is not None
    return args.cmd not in ("index", "simulate", "sbs", "nodes")


def run_command(args) -> int:
    """``args.fn(args)`` once its options are checked (every option's range, in one place): an error of ours is
    one line on stderr and its exit code, Ctrl-C is 130."""
    from ..core import settings, validate

    try:
        for config in getattr(args, "configs", ()):         # settings whose home is a config field
            settings.from_args(config, vars(args))
        validate.check_options(args.cmd, vars(args))
        return args.fn(args)
    except RLSTMError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def console() -> int:
    """The ``rlstm`` command (``[project.scripts]``): :func:`main` with its signals set first (:func:`startup`)."""
    startup()
    return main()
