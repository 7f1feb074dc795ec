"""Derive the polynomial of :func:`sim.numerics.atan_fast` (run with any Python that has mpmath).

atan(t) = t + t z P(z) with z = t², for |t| <= tan(π/8) (the range left after the two
reductions atan(a) = π/2 - atan(1/a) and atan(a) = π/4 + atan((a - 1)/(a + 1))).  P is the
least-squares polynomial of degree ``DEGREE`` to (atan(t)/t - 1)/z on ``NODES`` Chebyshev
points of [0, tan²(π/8)], computed in 60-digit arithmetic: near-minimax, and its error is
damped by z <= 0.1716 in atan.  The script prints the coefficients (lowest order first) and
the largest relative error of t + t z P(z) against mpmath's atan, in units of 2^-53.

Run: ``python3 docs/derivations/atan_poly.py``
"""

import mpmath as mp

mp.mp.dps = 60
DEGREE = 10
NODES = 200
Z_MAX = mp.tan(mp.pi / 8) ** 2


def target(z):
    if z == 0:
        return mp.mpf(-1) / 3
    t = mp.sqrt(z)
    return (mp.atan(t) / t - 1) / z


def main() -> None:
    zs = [Z_MAX * (1 - mp.cos(mp.pi * (k + 0.5) / NODES)) / 2 for k in range(NODES)]
    a = mp.matrix([[z ** j for j in range(DEGREE + 1)] for z in zs])
    b = mp.matrix([target(z) for z in zs])
    coeffs = mp.lu_solve(a.T * a, a.T * b)
    c = [float(coeffs[j]) for j in range(DEGREE + 1)]
    worst = mp.mpf(0)
    for k in range(2001):
        t = mp.tan(mp.pi / 8) * k / 2000
        if t == 0:
            continue
        z = t * t
        p = sum(mp.mpf(cj) * z ** j for j, cj in enumerate(c))
        worst = max(worst, abs((t + t * z * p) / mp.atan(t) - 1))
    print("coefficients (z^0 first):")
    for cj in c:
        print(f"    {cj!r},")
    print(f"largest relative error of the polynomial (exact arithmetic): {float(worst * 2 ** 53):.3f} x 2^-53")


if __name__ == "__main__":
    main()
