"""Exceptions of the physics layer.

Every error raised by :mod:`sim` derives from :class:`SimError`, itself a ``ValueError``,
so callers may catch either.  Messages name the parameter, the value and the allowed range.
"""

from __future__ import annotations


class SimError(ValueError):
    """Root of every error raised by the :mod:`sim` package."""


class ParameterError(SimError):
    """A model or instrument parameter is out of its allowed range or of the wrong type."""


class DirectionError(SimError):
    """Direction arrays have the wrong shape, are not finite, or are not unit length."""


class SpecError(SimError):
    """A sample spec (dict / TOML table) has an unknown key, a missing key or a bad value.

    Parameters
    ----------
    path : str
        Dotted key path of the offending entry, e.g. ``"sample.fresnel.conductor.material"``.
    message : str
        What is wrong and what is allowed.
    """

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        super().__init__(f"{path}: {message}")
