"""``python -m rlstm_utils``: see :mod:`rlstm_utils.cli`."""
import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
