"""Numba kernels of the scheduler: neighbour lists, nearest neighbour, 2-opt + Or-opt, Prim.

Tours are open paths over the rows of a pose array ``P`` ``(n, 4)`` with row 0 the start
(where the stages are); ``tour`` ``(n,)`` lists rows in visiting order with ``tour[0] = 0``
and ``pos`` is its inverse.  The local search optimizes the symmetric time
s = min(c(p, q), c(q, p)) of :mod:`gonio.schedule.motion` (segment reversals do not change an
s-length), over candidate moves restricted to each node's k nearest neighbours, with a
queue of "don't look" bits (Bentley 1992).  Moves:

* 2-opt: remove two edges, reconnect by reversing the path between them;
* Or-opt: move a segment of 1-3 nodes next to a neighbour of its first node, in either
  orientation (done as two or three reversals).

``improve`` stops after ``max_steps`` queue pops so that the caller can keep a wall-time
budget; the queue state persists in its arrays.

References
----------
J. L. Bentley, "Fast algorithms for geometric traveling salesman problems", ORSA J.
Computing 4 (1992) 387-411.  D. S. Johnson and L. A. McGeoch, "The traveling salesman
problem: a case study in local optimization", in *Local Search in Combinatorial
Optimization*, Wiley 1997.  R. C. Prim, "Shortest connection networks and some
generalizations", Bell Syst. Tech. J. 36 (1957) 1389-1401.
"""

from __future__ import annotations

import numpy as np

from gonio.schedule.motion import sym_time
from sim.numerics import JIT, njit

EPS = 1e-10


@njit(inline="always", **JIT)
def _reach(t, speed, accel):
    """Largest distance (rad) a rest-to-rest move covers in time ``t`` (s): T⁻¹(t), 0 if t <= 0."""
    if t <= 0.0:
        return 0.0
    if t >= 2.0 * speed / accel:
        return speed * (t - speed / accel)
    return 0.25 * accel * t * t


@njit(inline="always", **JIT)
def _insert(d, j, best_d, best_j):
    m = best_d.shape[0] - 1
    if d >= best_d[m]:
        return
    while m > 0 and best_d[m - 1] > d:
        best_d[m] = best_d[m - 1]
        best_j[m] = best_j[m - 1]
        m -= 1
    best_d[m] = d
    best_j[m] = j


@njit(**JIT)
def neighbours(P, k, axis, speed, accel, settle, backlash, comp):
    """The ``k`` rows nearest each row under s, ascending: ``(n, 4) -> (n, k)`` int64.

    Exact, by a sweep along ``axis``: rows are visited outward in that coordinate and the
    sweep stops once the axis alone, T(|Δ|) + settle <= s, needs longer than the k-th best.
    """
    n = P.shape[0]
    order = np.argsort(P[:, axis])
    x = P[order, axis]
    out = np.empty((n, k), dtype=np.int64)
    for r in range(n):
        i = order[r]
        best_d = np.full(k, np.inf)
        best_j = np.full(k, -1, dtype=np.int64)
        lo, hi = r - 1, r + 1
        while lo >= 0 or hi < n:
            reach = np.inf
            if best_d[k - 1] < np.inf:
                reach = _reach(best_d[k - 1] - settle[axis], speed[axis], accel[axis])
            moved = False
            if lo >= 0 and x[r] - x[lo] <= reach:
                _insert(sym_time(P, i, order[lo], speed, accel, settle, backlash, comp), order[lo], best_d, best_j)
                lo -= 1
                moved = True
            if hi < n and x[hi] - x[r] <= reach:
                _insert(sym_time(P, i, order[hi], speed, accel, settle, backlash, comp), order[hi], best_d, best_j)
                hi += 1
                moved = True
            if not moved:
                break
        out[i] = best_j
    return out


@njit(**JIT)
def rerank(P, candidates, k, speed, accel, settle, backlash, comp):
    """The ``k`` nearest under s among each row's ``candidates`` ``(n, m)``: ``-> (n, k)``.

    Entries equal to the row itself or out of range (a KD-tree's "missing") are skipped;
    unfilled slots are -1.
    """
    n = P.shape[0]
    out = np.empty((n, k), dtype=np.int64)
    for i in range(n):
        best_d = np.full(k, np.inf)
        best_j = np.full(k, -1, dtype=np.int64)
        for j in candidates[i]:
            if 0 <= j < n and j != i:
                _insert(sym_time(P, i, j, speed, accel, settle, backlash, comp), j, best_d, best_j)
        out[i] = best_j
    return out


@njit(**JIT)
def nearest_neighbour(P, neigh, axis, speed, accel, settle, backlash, comp):
    """Greedy path from row 0: always to the nearest unvisited row, ``-> tour (n,)``.

    The nearest unvisited neighbour list entry is taken when there is one; otherwise an
    exact sweep along ``axis`` over a linked list of the unvisited rows (sorted by that
    coordinate) finds the nearest, stopping at the axis-alone bound as in :func:`neighbours`.
    """
    n = P.shape[0]
    order = np.argsort(P[:, axis])
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    x = P[order, axis]
    left = np.arange(n) - 1  # linked list of unvisited ranks; -1 / n end it
    right = np.arange(n) + 1
    visited = np.zeros(n, dtype=np.bool_)
    tour = np.empty(n, dtype=np.int64)
    cur = 0
    for step in range(n):
        tour[step] = cur
        visited[cur] = True
        r = rank[cur]
        lo, hi = left[r], right[r]
        if lo >= 0:
            right[lo] = hi
        if hi < n:
            left[hi] = lo
        if step == n - 1:
            break
        nxt = -1
        for c in neigh[cur]:
            if c >= 0 and not visited[c]:
                nxt = c
                break
        if nxt < 0:
            best = np.inf
            while lo >= 0 or hi < n:
                reach = _reach(best - settle[axis], speed[axis], accel[axis]) if best < np.inf else np.inf
                moved = False
                if lo >= 0 and x[r] - x[lo] <= reach:
                    d = sym_time(P, cur, order[lo], speed, accel, settle, backlash, comp)
                    if d < best:
                        best, nxt = d, order[lo]
                    lo = left[lo]
                    moved = True
                if hi < n and x[hi] - x[r] <= reach:
                    d = sym_time(P, cur, order[hi], speed, accel, settle, backlash, comp)
                    if d < best:
                        best, nxt = d, order[hi]
                    hi = right[hi]
                    moved = True
                if not moved:
                    break
        cur = nxt
    return tour


@njit(inline="always", **JIT)
def _reverse(tour, pos, i, j):
    while i < j:
        a, b = tour[i], tour[j]
        tour[i], tour[j] = b, a
        pos[b], pos[a] = i, j
        i += 1
        j -= 1


@njit(inline="always", **JIT)
def _push(x, queue, inq, qstate):
    if not inq[x]:
        queue[(qstate[0] + qstate[1]) % queue.shape[0]] = x
        qstate[1] += 1
        inq[x] = True


@njit(**JIT)
def _two_opt(a, P, neigh, tour, pos, queue, inq, qstate, sp, ac, st, bl, comp):
    n = tour.shape[0]
    i = pos[a]
    if i < n - 1:  # replace (a, succ a) and (c, succ c) by (a, c) and (succ a, succ c)
        b = tour[i + 1]
        d_ab = sym_time(P, a, b, sp, ac, st, bl, comp)
        for c in neigh[a]:
            g1 = d_ab - sym_time(P, a, c, sp, ac, st, bl, comp)
            if g1 <= EPS:
                break
            j = pos[c]
            if j == n - 1:
                gain = g1
                d = b
            else:
                d = tour[j + 1]
                if d == a:
                    continue
                gain = g1 + sym_time(P, c, d, sp, ac, st, bl, comp) - sym_time(P, b, d, sp, ac, st, bl, comp)
            if gain > EPS and (j < n - 1 or j > i):
                if j > i:
                    _reverse(tour, pos, i + 1, j)
                else:
                    _reverse(tour, pos, j + 1, i)
                for x in (a, b, c, d):
                    _push(x, queue, inq, qstate)
                return True
    if i > 0:  # replace (pred a, a) and (pred c, c) by (a, c) and (pred a, pred c)
        b = tour[i - 1]
        d_ab = sym_time(P, b, a, sp, ac, st, bl, comp)
        for c in neigh[a]:
            g1 = d_ab - sym_time(P, a, c, sp, ac, st, bl, comp)
            if g1 <= EPS:
                break
            j = pos[c]
            if j == 0:
                continue
            d = tour[j - 1]
            if d == a:
                continue
            gain = g1 + sym_time(P, d, c, sp, ac, st, bl, comp) - sym_time(P, b, d, sp, ac, st, bl, comp)
            if gain > EPS:
                if j > i:
                    _reverse(tour, pos, i, j - 1)
                else:
                    _reverse(tour, pos, j, i - 1)
                for x in (a, b, c, d):
                    _push(x, queue, inq, qstate)
                return True
    return False


@njit(**JIT)
def _move_segment(tour, pos, i, k, jc, forward):
    """Move tour[i..k] next to position jc: after it (forward) or before it, reversed."""
    if forward:
        if jc > k:
            _reverse(tour, pos, i, k)
            _reverse(tour, pos, k + 1, jc)
            _reverse(tour, pos, i, jc)
        else:
            _reverse(tour, pos, jc + 1, i - 1)
            _reverse(tour, pos, i, k)
            _reverse(tour, pos, jc + 1, k)
    elif jc > k:
        _reverse(tour, pos, k + 1, jc - 1)
        _reverse(tour, pos, i, jc - 1)
    else:
        _reverse(tour, pos, jc, i - 1)
        _reverse(tour, pos, jc, k)


@njit(**JIT)
def _or_opt(a, P, neigh, tour, pos, queue, inq, qstate, sp, ac, st, bl, comp):
    n = tour.shape[0]
    i = pos[a]
    if i == 0:
        return False
    p = tour[i - 1]
    for length in range(1, 4):
        k = i + length - 1
        if k > n - 1:
            break
        s2 = tour[k]
        removed = sym_time(P, p, a, sp, ac, st, bl, comp)
        if k < n - 1:
            nx = tour[k + 1]
            removed += sym_time(P, s2, nx, sp, ac, st, bl, comp) - sym_time(P, p, nx, sp, ac, st, bl, comp)
        else:
            nx = p
        if removed <= EPS:
            continue
        for c in neigh[a]:
            jc = pos[c]
            if i <= jc <= k:
                continue
            d_ca = sym_time(P, c, a, sp, ac, st, bl, comp)
            if d_ca >= removed:
                break
            # forward: c, a .. s2, e   (e = succ c)
            if jc + 1 != i:
                if jc < n - 1:
                    e = tour[jc + 1]
                    added = d_ca + sym_time(P, s2, e, sp, ac, st, bl, comp) - sym_time(P, c, e, sp, ac, st, bl, comp)
                else:
                    e = c
                    added = d_ca
                if removed - added > EPS:
                    _move_segment(tour, pos, i, k, jc, True)
                    for x in (p, nx, a, s2, c, e):
                        _push(x, queue, inq, qstate)
                    return True
            # reversed: f, s2 .. a, c   (f = pred c)
            if jc >= 1 and jc - 1 != k:
                f = tour[jc - 1]
                added = sym_time(P, f, s2, sp, ac, st, bl, comp) + d_ca - sym_time(P, f, c, sp, ac, st, bl, comp)
                if removed - added > EPS:
                    _move_segment(tour, pos, i, k, jc, False)
                    for x in (p, nx, a, s2, c, f):
                        _push(x, queue, inq, qstate)
                    return True
    return False


@njit(**JIT)
def improve(P, neigh, tour, pos, queue, inq, qstate, sp, ac, st, bl, comp, max_steps):
    """Pop up to ``max_steps`` nodes and apply improving moves; ``-> (nodes left, moves)``."""
    steps = 0
    moves = 0
    n = queue.shape[0]
    while qstate[1] > 0 and steps < max_steps:
        a = queue[qstate[0]]
        qstate[0] = (qstate[0] + 1) % n
        qstate[1] -= 1
        inq[a] = False
        steps += 1
        if _two_opt(a, P, neigh, tour, pos, queue, inq, qstate, sp, ac, st, bl, comp) or \
                _or_opt(a, P, neigh, tour, pos, queue, inq, qstate, sp, ac, st, bl, comp):
            moves += 1
            _push(a, queue, inq, qstate)
    return qstate[1], moves


@njit(**JIT)
def path_length(P, tour, sp, ac, st, bl, comp):
    """s-length (s) of the path ``tour``."""
    total = 0.0
    for k in range(tour.shape[0] - 1):
        total += sym_time(P, tour[k], tour[k + 1], sp, ac, st, bl, comp)
    return total


@njit(**JIT)
def mst_weight(P, axis, sp, ac, st, bl, comp):
    """Weight (s) and degrees ``(n,)`` of the minimum spanning tree of all rows under s.

    Dense Prim, O(n²) time and O(n) memory (no distance matrix).  A row's key is only
    re-evaluated when its ``axis`` coordinate is within the distance that axis alone can
    cover in the key's time (T(|Δ|) + settle <= s), which skips most evaluations exactly.
    """
    n = P.shape[0]
    x = P[:, axis].copy()
    key = np.full(n, np.inf)
    reach = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    degree = np.zeros(n, dtype=np.int64)
    key[0] = 0.0
    total = 0.0
    u = 0
    for _ in range(n):
        done[u] = True
        total += key[u]
        if parent[u] >= 0:
            degree[u] += 1
            degree[parent[u]] += 1
        best = np.inf
        nxt = -1
        for v in range(n):
            if done[v]:
                continue
            if abs(x[v] - x[u]) <= reach[v]:
                d = sym_time(P, u, v, sp, ac, st, bl, comp)
                if d < key[v]:
                    key[v] = d
                    parent[v] = u
                    reach[v] = _reach(d - st[axis], sp[axis], ac[axis])
            if key[v] < best:
                best = key[v]
                nxt = v
        if nxt < 0:
            break
        u = nxt
    return total, degree
