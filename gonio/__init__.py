"""Acquisition layer: instrument facade, plans, scheduling, campaign runner, studies, CLI.

`gonio` may import `sim`, `drivers` and `tables`.
"""

from gonio.errors import GonioError, UsageError

__all__ = ["GonioError", "UsageError"]
