"""Compiled kernels of the RGL-EPFL measured BRDF: piecewise-bilinear 2-D warps.

A warp is a non-negative function on [0, 1]² sampled on an H x W node grid (x along W, y
along H), optionally one per *slice* of conditioning parameters (φi, θi), interpolated
linearly across the parameters.  For the VNDF the warp also holds the marginal (over y) and
conditional (x given y) CDFs of the bilinear density, each normalized by the slice's total,
and :func:`warp_invert` maps a point of the domain to the unit square (the inverse of the
sampling transform, Dupuy & Jakob 2018, Sec. 5).

Arrays: ``data`` (S, H·W), ``marg`` (S, H), ``cond`` (S, H·W) with S = n_phi·n_theta slices in
C order (phi major).  Parameter lookups return the base slice, the two strides (0 for a
parameter with one value) and the weights of the upper neighbours.
"""

from __future__ import annotations

import math


from sim.numerics import JIT, njit, prange


@njit(**JIT)
def build_cdfs(data, height, width, out_data, marg, cond):
    """Normalized density, marginal and conditional CDFs of each slice (trapezoid rule)."""
    for s in range(data.shape[0]):
        for y in range(height):
            acc = 0.0
            row = y * width
            cond[s, row] = 0.0
            for x in range(width - 1):
                acc += 0.5 * (data[s, row + x] + data[s, row + x + 1])
                cond[s, row + x + 1] = acc
        marg[s, 0] = 0.0
        acc = 0.0
        for y in range(height - 1):
            acc += 0.5 * (cond[s, (y + 1) * width - 1] + cond[s, (y + 2) * width - 1])
            marg[s, y + 1] = acc
        total = marg[s, height - 1]
        norm = 1.0 / total if total > 0.0 else 0.0
        for i in range(height * width):
            cond[s, i] *= norm
            out_data[s, i] = data[s, i] * norm
        for y in range(height):
            marg[s, y] *= norm


@njit(inline="always", **JIT)
def _interval(values, x):
    """Largest i in [0, n-2] with values[i] <= x (0 when n == 1)."""
    n = values.shape[0]
    if n < 2:
        return 0
    a, b = 0, n - 1
    while b - a > 1:
        m = (a + b) >> 1
        if values[m] <= x:
            a = m
        else:
            b = m
    return a


@njit(inline="always", **JIT)
def param_lookup(phi_vals, theta_vals, phi, theta):
    """(base slice, phi stride, theta stride, w_phi1, w_theta1) for linear parameter blending."""
    n_t = theta_vals.shape[0]
    ip = _interval(phi_vals, phi)
    it = _interval(theta_vals, theta)
    sp = n_t if phi_vals.shape[0] > 1 else 0
    st = 1 if n_t > 1 else 0
    wp = 0.0
    if sp > 0:
        wp = min(max((phi - phi_vals[ip]) / (phi_vals[ip + 1] - phi_vals[ip]), 0.0), 1.0)
    wt = 0.0
    if st > 0:
        wt = min(max((theta - theta_vals[it]) / (theta_vals[it + 1] - theta_vals[it]), 0.0), 1.0)
    return ip * n_t + it, sp, st, wp, wt


@njit(inline="always", **JIT)
def blend(arr, base, sp, st, wp, wt, idx):
    """Parameter-blended arr[slice, idx] over the (up to) four neighbouring slices."""
    v = (1.0 - wt) * arr[base, idx]
    if st > 0:
        v += wt * arr[base + st, idx]
    v *= 1.0 - wp
    if sp > 0:
        v1 = (1.0 - wt) * arr[base + sp, idx]
        if st > 0:
            v1 += wt * arr[base + sp + st, idx]
        v += wp * v1
    return v


@njit(inline="always", **JIT)
def _cell(u, n):
    """Cell index in [0, n-2] and fractional position of u ∈ [0, 1] on n nodes."""
    p = u * (n - 1)
    i = min(max(int(p), 0), n - 2)
    return i, p - i


@njit(inline="always", **JIT)
def warp_eval(arr, base, sp, st, wp, wt, height, width, x, y):
    """Bilinear value of the (parameter-blended) grid at domain point (x, y) ∈ [0, 1]²."""
    ix, fx = _cell(x, width)
    iy, fy = _cell(y, height)
    i = iy * width + ix
    v00 = blend(arr, base, sp, st, wp, wt, i)
    v10 = blend(arr, base, sp, st, wp, wt, i + 1)
    v01 = blend(arr, base, sp, st, wp, wt, i + width)
    v11 = blend(arr, base, sp, st, wp, wt, i + width + 1)
    return (1.0 - fy) * ((1.0 - fx) * v00 + fx * v10) + fy * ((1.0 - fx) * v01 + fx * v11)


@njit(inline="always", **JIT)
def warp_invert(data, marg, cond, base, sp, st, wp, wt, height, width, x, y):
    """Unit-square point whose image under the VNDF sampling warp is (x, y)."""
    ix, fx = _cell(x, width)
    iy, fy = _cell(y, height)
    i = iy * width + ix
    v00 = blend(data, base, sp, st, wp, wt, i)
    v10 = blend(data, base, sp, st, wp, wt, i + 1)
    v01 = blend(data, base, sp, st, wp, wt, i + width)
    v11 = blend(data, base, sp, st, wp, wt, i + width + 1)
    c0 = (1.0 - fy) * v00 + fy * v01
    c1 = (1.0 - fy) * v10 + fy * v11
    sx = fx * (c0 + 0.5 * fx * (c1 - c0))
    sx += (1.0 - fy) * blend(cond, base, sp, st, wp, wt, i) + fy * blend(cond, base, sp, st, wp, wt, i + width)
    row = iy * width
    r0 = blend(cond, base, sp, st, wp, wt, row + width - 1)
    r1 = blend(cond, base, sp, st, wp, wt, row + 2 * width - 1)
    norm = (1.0 - fy) * r0 + fy * r1
    sx = sx / norm if norm > 0.0 else 0.0
    sy = fy * (r0 + 0.5 * fy * (r1 - r0)) + blend(marg, base, sp, st, wp, wt, iy)
    return min(max(sx, 0.0), 1.0), min(max(sy, 0.0), 1.0)


@njit(inline="always", **JIT)
def _elevation(x, y, z):
    """Polar angle, stable near the pole: 2 asin(|w - n| / 2)."""
    return 2.0 * math.asin(min(0.5 * math.sqrt(x * x + y * y + (z - 1.0) * (z - 1.0)), 1.0))


@njit(inline="always", **JIT)
def _flip(a, s):
    """a with the sign flipped when s > 0 (a · -sign(s), sign(0) = +1)."""
    return -a if s >= 0.0 else a


@njit(parallel=True, **JIT)
def rgl_eval_rows(wi, wo, isotropic, reduction, jacobian, phi_vals, theta_vals, ndf, nh, nw,
                  sigma, gh, gw, vndf, marg, cond, vh, vw, spectra, sh, sw, out):
    """f_r·cos θo of the RGL model for rows of (wi, wo) into out (M, C).

    ``ndf`` (1, nh·nw) and ``sigma`` (1, gh·gw) are unconditioned grids; ``vndf``/``marg``/
    ``cond`` the VNDF warp (vh x vw per slice); ``spectra`` (C, S, sh·sw) one grid per channel.
    """
    inv_two_pi = 0.5 / math.pi
    for r in prange(wi.shape[0]):
        ix, iy, iz = wi[r, 0], wi[r, 1], wi[r, 2]
        ox, oy, oz = wo[r, 0], wo[r, 1], wo[r, 2]
        for c in range(out.shape[1]):
            out[r, c] = 0.0
        if iz <= 0.0 or oz <= 0.0:
            continue
        if reduction >= 2:
            sy = iy
            sx = ix if reduction == 4 else sy
            ix, iy, ox, oy = _flip(ix, sx), _flip(iy, sy), _flip(ox, sx), _flip(oy, sy)
        hx, hy, hz = ix + ox, iy + oy, iz + oz
        inv = 1.0 / math.sqrt(hx * hx + hy * hy + hz * hz)
        hx, hy, hz = hx * inv, hy * inv, hz * inv
        theta_i = _elevation(ix, iy, iz)
        phi_i = math.atan2(iy, ix)
        theta_m = _elevation(hx, hy, hz)
        phi_m = math.atan2(hy, hx)
        ui_x = math.sqrt(theta_i * (2.0 / math.pi))
        ui_y = (phi_i + math.pi) * inv_two_pi
        um_x = math.sqrt(theta_m * (2.0 / math.pi))
        um_y = ((phi_m - phi_i if isotropic else phi_m) + math.pi) * inv_two_pi
        um_y -= math.floor(um_y)
        base, sp, st, wp, wt = param_lookup(phi_vals, theta_vals, phi_i, theta_i)
        x, y = warp_invert(vndf, marg, cond, base, sp, st, wp, wt, vh, vw, um_x, um_y)
        factor = 1.0
        if jacobian:
            d = warp_eval(ndf, 0, 0, 0, 0.0, 0.0, nh, nw, um_x, um_y)
            g = warp_eval(sigma, 0, 0, 0, 0.0, 0.0, gh, gw, ui_x, ui_y)
            factor = d / (4.0 * g) if g > 0.0 else 0.0
        for c in range(out.shape[1]):
            v = warp_eval(spectra[c], base, sp, st, wp, wt, sh, sw, x, y)
            out[r, c] = max(v * factor, 0.0) / max(oz, 1e-9)
