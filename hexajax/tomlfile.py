"""TOML out: the inverse of ``tomllib.load`` for the tables hexajax writes (numbers, strings,
booleans, lists of them, one level of tables), so that a written file reads back as the
values that made it."""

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


def dumps(tables: dict, header: str = "") -> str:
    """``{table name: {key: value}}`` as TOML, with ``header`` as leading comment lines."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    for name, table in tables.items():
        lines += ["", f"[{name}]"] + [f"{k} = {value(v)}" for k, v in table.items()]
    return "\n".join(lines).lstrip("\n") + "\n"
