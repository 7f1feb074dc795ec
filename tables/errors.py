"""Exceptions of the data layer; all derive from :class:`TableError` (a ValueError).

Messages name what was wrong and where: a file error names the file, the field (or header
key, or dataset) and the problem, so a bad file from elsewhere can be diagnosed without a
debugger.
"""

from __future__ import annotations

import os


class TableError(ValueError):
    """Root of every error raised by the :mod:`tables` package."""


class GridError(TableError):
    """A grid, axis, parameterization or values array is inconsistent (names the axis)."""


class PrecisionError(GridError):
    """A storage precision other than float32 or float64 was asked for (names the value)."""


class FormatError(TableError):
    """A measured-data file is malformed or unsupported.

    Parameters
    ----------
    path : str or os.PathLike
        The offending file.
    field : str
        The header key, tensor field or record that was wrong.
    problem : str
        What was wrong, with the expected and the found value where known.
    """

    def __init__(self, path: str | os.PathLike, field: str, problem: str) -> None:
        self.path = os.fspath(path)
        self.field = field
        self.problem = problem
        super().__init__(f"{self.path}: field {field!r}: {problem}")


class StoreError(TableError):
    """An HDF5 campaign/table file is missing, malformed or used in the wrong mode.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    where : str
        The HDF5 object path or attribute (e.g. ``"/log/readings"``).
    problem : str
        What was wrong.
    """

    def __init__(self, path: str | os.PathLike, where: str, problem: str) -> None:
        self.path = os.fspath(path)
        self.where = where
        self.problem = problem
        super().__init__(f"{self.path}: {where}: {problem}")


class ExportError(TableError):
    """An image export or read-back failed (names the file and the channel)."""


class DeconvolutionError(TableError):
    """A deconvolution was asked for with a bad argument or could not be carried out
    (:mod:`tables.deconvolve`; the message names the argument)."""
