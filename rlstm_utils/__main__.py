"""``python -m rlstm_utils``: see :mod:`rlstm_utils.cli`."""
import sys

from .cli import main, startup

if __name__ == "__main__":
    startup()                                      # signals before the heavy imports of any command
    sys.exit(main())
