"""``python -m rlstm_utils``: see :mod:`rlstm_utils.cli`."""
import signal
import sys

from .cli import main, on_sigterm

if __name__ == "__main__":
    signal.signal(signal.SIGTERM, on_sigterm)      # before the heavy imports of any command
    sys.exit(main())
