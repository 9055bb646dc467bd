"""The project's errors: one base class, one subclass per kind of failure.

The command line (:mod:`rlstm_utils.cli`) maps each class to an exit code and a
one-line message; a library caller can catch :class:`RLSTMError` for all of them.

=================== ==== ==========================================================
class               exit raised for
=================== ==== ==========================================================
``DataError``       2    input data that cannot be used (names file, column, line)
``ConfigError``     2    a setting, option or notebook parameter out of range
``CheckpointError`` 3    saved models or scaler missing, corrupt or mismatched
``FeedError``       4    a live feed that cannot be reached or read
``FeedLost``        6    a live feed that was followed, then lost for good (status written)
``OutputError``     5    an output that cannot be written (full disk, locked by another run)
``ReportError``     1    a notebook of the report failed (names notebook and cell)
=================== ==== ==========================================================
"""
from __future__ import annotations


class RLSTMError(Exception):
    """Base of every error this project raises on purpose."""

    exit_code = 1


class DataError(RLSTMError, ValueError):
    """Input that cannot be used, with the place it was found."""

    exit_code = 2

    def __init__(self, message: str, *, file=None, column=None, row=None, line=None):
        where = []
        if file is not None:
            where.append(f"file {file}")
        if column is not None:
            where.append(f"column '{column}'")
        if line is not None:          # the file line (header = line 1) when the reader knows it
            where.append(f"line {line}")
        elif row is not None:
            where.append(f"row {row}")
        self.file, self.column, self.row, self.line = file, column, row, line
        super().__init__(f"{message} ({', '.join(where)})" if where else message)


class ConfigError(RLSTMError, ValueError):
    """A setting, command-line option or notebook parameter that is not allowed."""

    exit_code = 2


class CheckpointError(RLSTMError, ValueError):
    """Saved models (or their scaler) that are missing, corrupt or do not fit together."""

    exit_code = 3


class FeedError(RLSTMError, OSError):
    """A live ADS-B feed that cannot be reached or read."""

    exit_code = 4


class FeedLost(FeedError):
    """A live feed that delivered data and then was lost for good: the peer closed the connection or fell
    silent and ``--reconnect`` is used up. Not the normal end of an input: a monitor must see it."""

    exit_code = 6


class OutputError(RLSTMError, OSError):
    """An output file that cannot be written: a full disk, an I/O error, or held by another run."""

    exit_code = 5


class CapacityError(RLSTMError, RuntimeError):
    """Traffic denser than the service holds (its message names the density it can hold): refused in one line
    instead of an allocation error minutes later."""

    exit_code = 2


class ReportError(RLSTMError, RuntimeError):
    """A notebook of the report failed; the message names the notebook and the cell."""

    exit_code = 1
