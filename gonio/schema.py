"""A small declarative schema checker for campaign files (TOML tables).

It collects *every* problem in a document, each with its dotted key path, instead of
stopping at the first one, so a user fixes a campaign file in one pass.  A schema is a
mapping ``key -> Field`` (or ``Table`` for a nested table).  :func:`check` returns the
normalized document (defaults filled in) and the list of problems.

Example
-------
>>> schema = {"seed": Field(int, default=0, lo=0), "name": Field(str)}
>>> check({"seed": -1}, schema, "campaign")[1]
['campaign.seed: must be >= 0; got -1', 'campaign.name: is required']
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

_REQUIRED = object()


@dataclass(frozen=True)
class Field:
    """One key of a table.

    Parameters
    ----------
    kind : type or tuple of types
        Accepted Python type(s) after TOML parsing (``float`` also accepts ``int``).
    default : object, optional
        Value used when the key is absent; without it the key is required.
    choices : tuple, optional
        Allowed values.
    lo, hi : float, optional
        Inclusive numeric bounds (for numbers, and for every item of a list of numbers).
    items : type, optional
        For ``list`` fields: the type of every item.
    check : callable, optional
        Extra validation ``value -> error message or None``.
    doc : str
        One line for ``--help`` style listings.
    """

    kind: type | tuple[type, ...]
    default: Any = _REQUIRED
    choices: tuple | None = None
    lo: float | None = None
    hi: float | None = None
    items: type | None = None
    check: Callable[[Any], str | None] | None = None
    doc: str = ""


@dataclass(frozen=True)
class Table:
    """A nested table with its own schema; ``open=True`` accepts any keys (e.g. a sample spec)."""

    fields: Mapping[str, Any] = field(default_factory=dict)
    required: bool = True
    open: bool = False
    doc: str = ""


def _type_ok(value: Any, kind: type | tuple[type, ...]) -> bool:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if isinstance(value, bool) and bool not in kinds:
        return False
    if float in kinds and isinstance(value, int) and not isinstance(value, bool):
        return True
    return isinstance(value, kinds)


def _type_name(kind: type | tuple[type, ...]) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join({"str": "string", "int": "integer", "float": "number", "bool": "boolean",
                        "list": "list", "dict": "table"}.get(k.__name__, k.__name__) for k in kinds)


def _a(kind: type | tuple[type, ...]) -> str:
    """The type's name with its article: "a string", "an integer"."""
    name = _type_name(kind)
    return f"{'an' if name[0] in 'aeiou' else 'a'} {name}"


def _check_number(path: str, value: Any, spec: Field) -> list[str]:
    problems = []
    if spec.lo is not None and value < spec.lo:
        problems.append(f"{path}: must be >= {spec.lo:g}; got {value!r}")
    if spec.hi is not None and value > spec.hi:
        problems.append(f"{path}: must be <= {spec.hi:g}; got {value!r}")
    return problems


def _check_field(path: str, value: Any, spec: Field) -> list[str]:
    if not _type_ok(value, spec.kind):
        return [f"{path}: must be {_a(spec.kind)}; got {type(value).__name__} {value!r}"]
    problems: list[str] = []
    if spec.choices is not None and value not in spec.choices:
        problems.append(f"{path}: must be one of {', '.join(map(repr, spec.choices))}; got {value!r}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        problems += _check_number(path, value, spec)
    if isinstance(value, list) and spec.items is not None:
        for j, item in enumerate(value):
            if not _type_ok(item, spec.items):
                problems.append(f"{path}[{j}]: must be {_a(spec.items)}; got {item!r}")
            elif isinstance(item, (int, float)) and not isinstance(item, bool):
                problems += _check_number(f"{path}[{j}]", item, spec)
    if not problems and spec.check is not None:
        message = spec.check(value)
        if message:
            problems.append(f"{path}: {message}")
    return problems


def check(data: Any, schema: Mapping[str, Any], path: str) -> tuple[dict, list[str]]:
    """Validate ``data`` against ``schema``; return (normalized copy, problems)."""
    if not isinstance(data, Mapping):
        return {}, [f"{path}: must be a table; got {type(data).__name__}"]
    result: dict[str, Any] = {}
    problems: list[str] = []
    for key in sorted(set(data) - set(schema)):
        problems.append(f"{path}.{key}: unknown key (allowed: {', '.join(sorted(schema))})")
    for key, spec in schema.items():
        sub = f"{path}.{key}"
        if isinstance(spec, Table):
            if key not in data:
                if spec.required:
                    problems.append(f"{sub}: table is required")
                elif not spec.open:
                    result[key] = check({}, spec.fields, sub)[0]  # defaults only
                continue
            if spec.open:
                if isinstance(data[key], Mapping):
                    result[key] = dict(data[key])
                else:
                    problems.append(f"{sub}: must be a table; got {type(data[key]).__name__}")
                continue
            result[key], more = check(data[key], spec.fields, sub)
            problems += more
        elif key in data:
            more = _check_field(sub, data[key], spec)
            problems += more
            if not more:
                result[key] = data[key]
        elif spec.default is _REQUIRED:
            problems.append(f"{sub}: is required")
        else:
            result[key] = spec.default
    return result, problems
