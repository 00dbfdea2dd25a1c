"""The errors of user mistakes: one line naming file, field and row.

:class:`FlexobsError` is the base of every error flexobs raises for a user mistake (a bad
scenario name, key or value, a file that cannot be read, a bad command-line option), so a
script catches one type; its message is the one line the command line prints.
"""

from __future__ import annotations

import os


class FlexobsError(Exception):
    """A user mistake, reported in one line (``flexobs.FlexobsError``)."""


class DataError(FlexobsError, ValueError):
    """Bad input data or configuration, reported in one line.

    The message reads ``FILE: FIELD: row ROW: PROBLEM`` with the parts that
    are known, for example
    ``imu.csv: column wz: line 12: not a number ('abc')`` or
    ``run.h5: /imu/t: index 4410 (t = 2.205 s): time not strictly increasing``.

    Parameters
    ----------
    problem : str
        What is wrong, in a few words.
    file : path, optional
    field : str, optional
        Column, key or data-set path.
    row : str, optional
        Where: ``"line 12"``, ``"index 4410 (t = 2.205 s)"``.
    """

    def __init__(
        self,
        problem: str,
        *,
        file: str | os.PathLike[str] | None = None,
        field: str | None = None,
        row: str | None = None,
    ) -> None:
        self.problem = problem
        self.file = None if file is None else os.fspath(file)
        self.field = field
        self.row = row
        parts = [p for p in (self.file, field, row) if p]
        super().__init__(": ".join([*parts, problem]))
