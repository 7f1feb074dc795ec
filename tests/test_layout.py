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


# The rooms of gonio (their package docstrings): what each may import of gonio.
GONIO_ROOMS = {
    "gonio/schedule": {"gonio.schedule", "gonio.poses", "gonio.errors"},
    "gonio/instrument": {"gonio.instrument", "gonio.poses", "gonio.errors"},
}
GONIO_NEVER = {
    "gonio/campaign": {"gonio.study", "gonio.commands"},
    "gonio/study": {"gonio.commands"},
}


def _imported_gonio_modules(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.update(f"{node.module}.{alias.name}" if node.module == "gonio" else node.module
                         for alias in node.names)
    return {n for n in names if n.split(".")[0] == "gonio"}


def _room_of(name: str, rooms) -> str | None:
    return next((r for r in rooms if name == r.replace("/", ".") or name.startswith(r.replace("/", ".") + ".")), None)


@pytest.mark.parametrize("room", sorted(GONIO_ROOMS) + sorted(GONIO_NEVER))
def test_gonio_rooms_import_what_their_docstring_allows(room):
    offenders = []
    for path in sorted((ROOT / room).rglob("*.py")):
        for name in sorted(_imported_gonio_modules(path)):
            allowed = GONIO_ROOMS.get(room)
            bad = (allowed is not None and _room_of(name, allowed) is None) or \
                (room in GONIO_NEVER and _room_of(name, GONIO_NEVER[room]) is not None)
            if bad:
                offenders.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not offenders, "\n".join(offenders)
