"""Exceptions of the acquisition layer; all derive from :class:`GonioError` (a RuntimeError)."""

from __future__ import annotations


class GonioError(RuntimeError):
    """Root of every error raised by the :mod:`gonio` package."""


class UsageError(GonioError):
    """The command line or a campaign file is malformed (exit status 2)."""
