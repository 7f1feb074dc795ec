"""sim.numerics building blocks: the prefetch hint and the small-work thread rule."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from sim.numerics import JIT, njit, prefetch, threads_for


@njit(**JIT)
def _sum_with_prefetch(a, ahead):
    """Sum of a, hinting the line ``ahead`` elements on (past the end near the end)."""
    address = a.ctypes.data
    total = 0.0
    for i in range(a.shape[0]):
        prefetch(address + 8 * (i + ahead))
        total += a[i]
    return total


def test_prefetch_is_only_a_hint_even_past_the_array():
    a = np.arange(1000, dtype=np.float64)
    assert _sum_with_prefetch(a, 16) == a.sum()
    assert _sum_with_prefetch(a, 1 << 40) == a.sum()  # far outside any mapping: no fault


def test_prefetch_takes_an_integer_address_not_an_array():
    @numba.njit
    def wrong(a):
        prefetch(a)

    with pytest.raises(numba.core.errors.TypingError):
        wrong(np.zeros(3))


def test_threads_for_small_work_runs_on_one_thread_and_restores():
    before = numba.get_num_threads()
    with threads_for(10):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == before
