"""Exceptions of the codecs; all derive from :class:`tables.errors.TableError`."""

from __future__ import annotations

from tables.errors import TableError


class CodecError(TableError):
    """A codec was given a table or parameters it cannot encode (names the parameter)."""


class CodecFormatError(CodecError):
    """An HDF5 group does not hold a valid encoded table (names the group and the item)."""

    def __init__(self, where: str, problem: str) -> None:
        self.where = where
        self.problem = problem
        super().__init__(f"{where}: {problem}")


class FitError(CodecError):
    """An analytic fit failed (the optimizer did not converge, or the data cannot be fitted)."""
