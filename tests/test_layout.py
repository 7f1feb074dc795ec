"""Project-wide checks: the import name `tables` is ours, and layers import one way only."""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

# DESIGN.md: sim imports nothing of ours; tables and drivers may import sim; gonio all.
FORBIDDEN = {
    "sim": {"tables", "drivers", "gonio"},
    "tables": {"drivers", "gonio"},
    "drivers": {"tables", "gonio"},
}


def test_tables_is_this_project_not_pytables():
    import tables

    assert getattr(tables, "IS_GONIO_TABLES", False), f"`import tables` gave {tables.__file__}, not ours"
    assert pathlib.Path(tables.__file__).resolve().parent == ROOT / "tables"


def _imported_top_levels(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_layers_import_one_way(package):
    offenders = []
    for path in sorted((ROOT / package).rglob("*.py")):
        bad = _imported_top_levels(path) & FORBIDDEN[package]
        if bad:
            offenders.append(f"{path.relative_to(ROOT)} imports {sorted(bad)}")
    assert not offenders, "\n".join(offenders)
