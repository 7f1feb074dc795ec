"""Exceptions of the data layer; all derive from :class:`TableError` (a ValueError)."""

from __future__ import annotations


class TableError(ValueError):
    """Root of every error raised by the :mod:`tables` package."""
