"""TOML out: the inverse of ``tomllib.load`` for the tables hexajax writes (numbers, strings,
booleans, lists of them, tables of them and arrays of such tables), so that a written file
reads back as the values that made it."""

from __future__ import annotations

import numpy as np


def value(v) -> str:
    """One TOML value."""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def _tables(v) -> bool:
    """An array of tables ([[name]]): a non-empty list of dicts."""
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dumps(tables: dict, header: str = "") -> str:
    """``{key: value, table name: {key: value}, array name: [{key: value}, ...]}`` as TOML
    (the plain keys first, as TOML requires), with ``header`` as leading comment lines."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    plain = {k: v for k, v in tables.items() if not isinstance(v, dict) and not _tables(v)}
    lines += [f"{k} = {value(v)}" for k, v in plain.items()]
    for name, table in tables.items():
        if isinstance(table, dict):
            lines += ["", f"[{name}]"] + [f"{k} = {value(v)}" for k, v in table.items()]
        elif _tables(table):
            for entry in table:
                lines += ["", f"[[{name}]]"] + [f"{k} = {value(v)}" for k, v in entry.items()]
    return "\n".join(lines).lstrip("\n") + "\n"
