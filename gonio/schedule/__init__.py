"""Motion scheduling: the stages' motion-time metric and the orders that minimise it.

Modules:

* :mod:`gonio.schedule.motion` - :class:`MotionModel`, the motion time of the four
  concurrent stages between poses (numba kernels);
* :mod:`gonio.schedule.tour` - numba kernels of the tour search: neighbour lists, nearest
  neighbour, 2-opt + Or-opt, Prim;
* :mod:`gonio.schedule.scheduler` - the orders (:func:`plan_order`, :func:`serpentine`,
  :func:`optimize`), :func:`lower_bound` and :class:`Scheduler`, the ``order`` plans take.

Imports: ``sim`` (the stages' configuration and trapezoidal profiles, numerics) and of
``gonio`` only :mod:`gonio.poses` and :mod:`gonio.errors`: plans and campaigns use the
scheduler, never the other way.  This package re-exports the scheduler's public names and
:class:`MotionModel`.
"""

from gonio.schedule.motion import MotionModel
from gonio.schedule.scheduler import (
    Schedule, Scheduler, candidates, lower_bound, optimize, plan_order, schedule, serpentine,
)

__all__ = ["plan_order", "serpentine", "candidates", "optimize", "lower_bound", "schedule", "Schedule", "Scheduler",
           "MotionModel"]
