"""Tunable gains: every gain declares its tuning range, unit and scaling next to its definition.

    @pytree_dataclass
    class TDCGains:
        omega_n: jnp.ndarray = gain(lo=0.5, hi=12.0, unit="rad/s", why="...")

A controller may narrow or widen a range for one of its forms (``range_overrides``, e.g. the
INDI form's B̂⁻¹). ``declared(gains)`` walks a gains pytree (nested dataclasses included, e.g.
``outer``) and returns {dotted path: Range}; ``get``/``replace`` read and set a gain by that
path. The tuner (``tuning.params``) maps every free gain log-uniformly into its range, so one
mechanism serves the TDC, PID, heave/yaw loops and the sensor processing alike. A gain's width
(1 scalar, or 2 for [roll, pitch]) is the size of its value.
"""

from __future__ import annotations

import dataclasses

RANGE_KEY = "tuning_range"


@dataclasses.dataclass(frozen=True)
class Range:
    """Tuning bounds of one gain (log-uniform between lo and hi)."""

    lo: float
    hi: float
    unit: str
    per_inertia: bool = False  # lo and hi are multiples of the model's roll/pitch inertia
    why: str = ""  # where the bounds come from

    def __post_init__(self):
        if not 0.0 < self.lo < self.hi:
            raise ValueError(f"tuning range needs 0 < lo < hi, got {self.lo}, {self.hi}")


def gain(*, lo: float, hi: float, unit: str, per_inertia: bool = False, why: str = "",
         default=dataclasses.MISSING, **field_kwargs):  # fmt: skip
    """A dataclass field that is a tunable gain (a traced pytree leaf) with its tuning range."""
    meta = {RANGE_KEY: Range(lo, hi, unit, per_inertia, why)}
    return dataclasses.field(default=default, metadata=meta, **field_kwargs)


def declared(obj, prefix: str = "") -> dict[str, Range]:
    """{dotted path: Range} of the declared gains of dataclass ``obj`` and its nested ones."""
    out = {}
    for f in dataclasses.fields(obj):
        rng = f.metadata.get(RANGE_KEY)
        if rng is not None:
            out[prefix + f.name] = rng
        elif dataclasses.is_dataclass(getattr(obj, f.name, None)):
            out |= declared(getattr(obj, f.name), f"{prefix}{f.name}.")
    return out


def get(obj, path: str):
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def replace(obj, path: str, value):
    """``obj`` with the gain at ``path`` (dotted) replaced."""
    head, _, rest = path.partition(".")
    if not rest:
        return dataclasses.replace(obj, **{head: value})
    return dataclasses.replace(obj, **{head: replace(getattr(obj, head), rest, value)})
