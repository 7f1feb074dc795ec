"""``gonio query FILE --wi-deg θ,φ --wo-deg θ,φ``: evaluate a stored table at one direction pair.

Angles are degrees: θ from the normal, φ the azimuth from the tangent x toward y.  Prints
f_r (1/sr, no cosine factor) per channel, then how far the nearest measured node is
(:func:`tables.support.support`) and whether the interpolation used measured nodes only: a
table answers everywhere, and an answer far from its measured cells is a guess.
"""

from __future__ import annotations

import argparse
from typing import Any

from gonio.commands.info import PROBE_S
from gonio.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("query", help="f_r of a stored table at (wi, wo)", description=__doc__)
    p.add_argument("file", metavar="FILE", help="an .h5 campaign/table file or a MERL .binary")
    p.add_argument("--wi-deg", required=True, metavar="θ,φ", help="light direction, degrees")
    p.add_argument("--wo-deg", required=True, metavar="θ,φ", help="detector direction, degrees")
    p.add_argument("--table", default=None, help="table name (default: the only / first one)")
    p.add_argument("--method", choices=("nearest", "linear", "cubic"), default=None, help="interpolation")
    p.set_defaults(func=run)


def normalized_direction(text: str, option: str) -> tuple[float, float]:
    """``"θ,φ"`` in degrees -> (θ, φ) with θ in [0, 90] and φ in [0, 360).

    A negative θ (in-plane convention: the other side of the normal) is θ = |θ| at φ + 180°;
    φ is taken modulo 360.  θ beyond ±90° (below the horizon) and non-finite values are
    refused with a :class:`~gonio.errors.UsageError` naming the option.
    """
    import math

    try:
        theta, phi = (float(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"{option} {text!r}: expected θ,φ in degrees, e.g. 30,0") from None
    if not (math.isfinite(theta) and math.isfinite(phi)):
        raise UsageError(f"{option} {text!r}: θ and φ must be finite numbers of degrees")
    if not -90.0 <= theta <= 90.0:
        raise UsageError(f"{option} {text!r}: θ must lie in [-90, 90] degrees (a negative θ is the "
                         f"mirror side, φ + 180°); got {theta:g}")
    if theta < 0.0:
        theta, phi = -theta, phi + 180.0
    return theta, phi % 360.0 + 0.0


def parse_direction(text: str, option: str):
    """``"30,90"`` -> unit vector (3,) of θ = 30°, φ = 90° (see :func:`normalized_direction`);
    an angle that had to be normalized is said on stderr."""
    import sys

    import numpy as np

    from sim.geometry import spherical_to_cartesian

    theta, phi = normalized_direction(text, option)
    given = tuple(float(x) for x in text.split(","))
    if given != (theta, phi):
        print(f"{option} {text}: taken as θ = {theta:g}°, φ = {phi:g}°", file=sys.stderr)
    return spherical_to_cartesian(np.radians(theta), np.radians(phi))


#: Table kinds stored beside the gridded /tables, in the order a default pick looks at them.
OTHER_KINDS = ("refined", "warped")


def other_tables(path: str) -> dict[str, str]:
    """Names of the refined and warped tables of an HDF5 file, each with its kind."""
    from tables.h5groups import names

    if not path.endswith((".h5", ".hdf5")):
        return {}
    found: dict[str, str] = {}
    for kind in OTHER_KINDS:
        for name in names(path, kind):
            found.setdefault(name, kind)
    return found


def load_other(path: str, name: str, kind: str) -> Any:
    """The refined or warped table ``name`` of a file."""
    from tables.refined.store import load_refined
    from tables.h5warped import load_warped

    return load_refined(path, name) if kind == "refined" else load_warped(path, name)


def pick_table(path: str, name: str | None):
    """The named table of a file (or its first one): gridded, else refined, else warped."""
    import tables

    found = tables.open(path, timeout_s=PROBE_S)
    others = {k: v for k, v in other_tables(path).items() if k not in found}
    if not len(found) and not others:
        raise UsageError(f"{path} holds no table (run or resume the campaign to grid one)")
    if name is None:
        name = next(iter(found), None) or next(iter(others))
    if name in found:
        return found[name]
    if name in others:
        return load_other(path, name, others[name])
    raise UsageError(f"no table {name!r} in {path}; it holds {sorted(list(found) + list(others))}")


def run(args: argparse.Namespace) -> int:
    wi, wo = parse_direction(args.wi_deg, "--wi-deg"), parse_direction(args.wo_deg, "--wo-deg")
    table = pick_table(args.file, args.table)
    if args.method:
        if not hasattr(table, "with_method"):
            raise UsageError(f"--method: the {type(table).__name__} in {args.file} has its own interpolation; "
                             "--method applies to gridded tables")
        table = table.with_method(args.method)
    values = table.eval(wi, wo).reshape(-1)
    names = getattr(table, "wavelengths_nm", None) or range(len(values))
    for key, v in zip(names, values):
        label = f"{key:g} nm" if isinstance(key, float) else f"channel {key}"
        print(f"{label}: {v:.6g} 1/sr")
    print_support(table, wi, wo)
    return 0


def print_support(table, wi, wo) -> None:
    """The nearest measured node's distance and whether only measured nodes were blended."""
    from tables import Table
    from tables.support import support

    if not isinstance(table, Table):
        return  # encoded, warped and refined tables have no measured-cell mask (info counts their nodes)
    s = support(table, wi, wo)
    used = "measured nodes only" if bool(s.measured) else "filled (unmeasured) nodes too"
    print(f"nearest measured node: {float(s.distance_deg):.3g}° away; interpolated from {used}")
