"""One field declaration for every config table and command option: default, valid range,
unit and meaning (``declared``), read by ``hexajax.schema.read``, walked by the config reference
and turned into command-line options by ``hexajax.cli.common.add_declared``.

Free of numpy and jax: the command line is parsed from these declarations before jax loads.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from typing import Any

__all__ = ["SCHEMA_KEY", "SEED_MAX", "Declared", "declared", "specs"]

SCHEMA_KEY = "schema"  # a field's Declared, in its dataclass metadata
SEED_MAX = 2**31 - 1  # PRNG seeds and counts of seeds: what every platform's int32 holds


@dataclasses.dataclass(frozen=True)
class Declared:
    """A field's declaration: valid range (numbers), allowed names (a name, or lists of names),
    unit and meaning; the default is the dataclass field's own.

    ``length``: a list of exactly that many numbers, each in the range. ``parse``: the reader of
    a value that no range says (a turbulence name or a number; one number or three), called as
    ``parse(table, key, where, declaration)``, with ``accepted`` its accepted values in words;
    ``write``: its inverse, the TOML value of a field's value (a W20 back to its level's name),
    for ``hexajax.schema.table``."""

    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    doc: str = ""
    choices: tuple[str, ...] = ()
    lo_open: bool = False  # lo itself is outside the range (> lo)
    length: int = 0
    parse: Callable[[dict, str, str, Declared], Any] | None = None
    accepted: str = ""
    write: Callable[[Any], Any] | None = None
    integer: bool = False  # a count in a float field (a latency in whole steps)

    @property
    def allowed(self) -> str:
        """The range in words, for a one-line error: '> 0 and <= 1000'."""
        text = f"{'>' if self.lo_open else '>='} {self.lo:g}"
        return text + (f" and <= {self.hi:g}" if math.isfinite(self.hi) else "")

    def accepts(self, value: float) -> bool:
        """``value`` is a finite number within the range."""
        above = self.lo < value if self.lo_open else self.lo <= value
        return math.isfinite(value) and above and value <= self.hi


def declared(
    default,
    lo=-math.inf,
    hi=math.inf,
    unit="",
    doc="",
    choices=(),
    lo_open=False,
    length=0,
    parse=None,
    accepted="",
    factory=None,
    write=None,
    integer=False,
):
    """A dataclass field with its ``Declared`` metadata (``hexajax.schema.read`` checks it);
    ``factory``: makes the default (an array), instead of ``default``."""
    spec = Declared(
        lo, hi, unit, doc, tuple(choices), lo_open, length, parse, accepted, write, integer
    )
    meta = {SCHEMA_KEY: spec}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def specs(cls) -> dict[str, Declared]:
    """{field name: its declaration} of a dataclass's declared fields, in field order."""
    return {
        f.name: f.metadata[SCHEMA_KEY] for f in dataclasses.fields(cls) if SCHEMA_KEY in f.metadata
    }
