"""Exceptions of the serial driver layer; all derive from :class:`DriverError` (an OSError)."""

from __future__ import annotations


class DriverError(OSError):
    """Root of every error raised by the :mod:`drivers` package."""
