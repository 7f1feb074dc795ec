"""Every numba kernel a campaign uses is loaded from the on-disk cache in a fresh process.

A kernel that misses its cache costs its whole compile in every process (``gonio query``
took 5-8 s for one value; a small campaign 24 s instead of 4).  Two ways it happened: a
kernel compiled with ``cache=False`` from another kernel's source, and a closure over a
compiled dispatcher (numba's cache key pickles closure cells, and a dispatcher pickles
differently in every process, so every run missed and appended a cache entry).
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import textwrap

ROOT = pathlib.Path(__file__).resolve().parents[2]

CHILD = textwrap.dedent("""
    import gc, json, sys
    from numba.core.dispatcher import Dispatcher
    from gonio.cli import main
    OURS = {"sim", "tables", "drivers", "gonio"}
    code = main(["run", sys.argv[1]])
    import tables
    with tables.open(sys.argv[2]) as tf:
        for name in tf:
            tf[name].eval([[0.0, 0.0, 1.0]], [[0.6, 0.0, 0.8]])
    misses = {}
    for obj in gc.get_objects():
        if not isinstance(obj, Dispatcher) or obj.py_func.__module__.split(".")[0] not in OURS:
            continue
        cached = obj._cache.__class__.__name__ == "FunctionCache"
        n = sum(obj.stats.cache_misses.values()) if cached else len(obj.overloads)  # uncached: every compile
        if n:
            misses[obj.py_func.__module__ + "." + obj.py_func.__qualname__] = n
    print("MISSES " + json.dumps(misses))
    sys.exit(code)
""")

CAMPAIGN = """
name = "cache check"
seed = 1
[sample]
model = "microfacet"
distribution = "ggx"
alpha = 0.25
fresnel = { conductor = { material = "Au" } }
[plan]
kind = "half_diff"
n_theta_h = 3
n_theta_d = 3
n_phi_d = 3
order = "scheduled"
[output]
file = "cache.h5"
exr = "cache.exr"
"""


def _run(tmp: pathlib.Path) -> dict:
    for name in ("cache.h5", "cache.exr"):
        (tmp / name).unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", CHILD, str(tmp / "c.toml"), str(tmp / "cache.h5")],
                          capture_output=True, text=True, env=env, timeout=600, cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-2000:]
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("MISSES "))
    return json.loads(line[len("MISSES "):])


def test_a_second_process_compiles_no_kernel(tmp_path):
    (tmp_path / "c.toml").write_text(CAMPAIGN)
    _run(tmp_path)  # may compile (a fresh clone); fills the cache
    assert _run(tmp_path) == {}
