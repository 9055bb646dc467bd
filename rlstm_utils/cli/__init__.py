"""Command line: ``python -m rlstm_utils COMMAND`` (or ``rlstm COMMAND``).

One module per command, each with ``add_parser(subparsers)`` and ``run(args) -> int``;
:func:`main` registers them in :data:`COMMANDS` order and maps the project's
errors (:mod:`rlstm_utils.core.errors`) to one message on stderr and an exit code:
2 bad data or settings, 3 checkpoints, 4 feed, 1 a failed report, 130 Ctrl-C.
To add a command, write ``cli/<name>.py`` and add its name to :data:`COMMANDS`.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from ..core.errors import RLSTMError

COMMANDS = ("report", "index", "simulate", "evaluate", "sweep", "follow", "sbs")

log = logging.getLogger("rlstm_utils")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m rlstm_utils", description=__doc__.splitlines()[0],
                                epilog=f"commands: {', '.join(COMMANDS)}; "
                                       "`python -m rlstm_utils COMMAND --help` for each")
    p.add_argument("-v", "--verbose", action="store_true", help="debug messages on stderr")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"{__name__}.{name}")
        module.add_parser(sub).set_defaults(fn=module.run)
    return p


def on_sigterm(signum, frame):
    """SIGTERM ends a run like Ctrl-C: one message, exit 130, no results that look complete.
    Installed by ``python -m rlstm_utils`` before anything else is imported."""
    raise KeyboardInterrupt


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s", stream=sys.stderr)
    log.setLevel(logging.DEBUG if args.verbose else logging.INFO)     # ours at INFO, other libraries' warnings
    try:
        import torch

        from ..core import validate

        # the networks are tiny: more torch threads only spin (10x slower on a busy machine);
        # the native kernels have their own threads (RLSTM_THREADS)
        torch.set_num_threads(1)

        validate.check_options(args.cmd, vars(args))   # every option's range, in one place
        return args.fn(args)
    except RLSTMError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def console() -> int:
    """The ``rlstm`` command (``[project.scripts]``): :func:`main` with SIGTERM handled."""
    import signal

    signal.signal(signal.SIGTERM, on_sigterm)
    return main()
