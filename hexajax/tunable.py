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

Each gain also declares the values it accepts at all (``valid``, absolute units, wider than the
tuning range): the one range every reader applies — a config's [tdc]/[pid] table, a gains file,
a tune's [start] and the gains dataclasses' own constructors (``check_fields``). A gain is a
declared field like every config key (a ``hexajax.fields.Declared`` of its valid range, unit and
meaning under the field's ``SCHEMA_KEY`` metadata, ``Range.spec``), plus its tuning range.
"""

from __future__ import annotations

import dataclasses
import functools

from hexajax.fields import SCHEMA_KEY, Declared

RANGE_KEY = "tuning_range"
GAIN_MAX = 1000.0  # the default upper limit of a gain: a typing error beyond it, not a design


@dataclasses.dataclass(frozen=True)
class Range:
    """Tuning bounds of one gain (log-uniform between lo and hi)."""

    lo: float
    hi: float
    unit: str
    per_inertia: bool = False  # lo and hi are multiples of the model's roll/pitch inertia
    why: str = ""  # where the bounds come from
    valid: tuple[float, float] = (0.0, GAIN_MAX)  # what any input may set (absolute units)
    valid_lo_open: bool = False  # the lower valid bound itself is refused (0 freezes a filter)

    def __post_init__(self):
        if not 0.0 < self.lo < self.hi:
            raise ValueError(f"tuning range needs 0 < lo < hi, got {self.lo}, {self.hi}")
        if not self.per_inertia and not self.valid[0] <= self.lo < self.hi <= self.valid[1]:
            raise ValueError(
                f"tuning range [{self.lo}, {self.hi}] must lie in the valid range {self.valid}"
            )

    @functools.cached_property
    def spec(self) -> Declared:
        """The gain's field declaration: what any input may set, its unit and meaning."""
        lo, hi = self.valid
        return Declared(lo, hi, self.unit, self.why, lo_open=self.valid_lo_open)

    @property
    def allowed(self) -> str:
        """The valid range in words, for a one-line error: '> 0 and <= 1000'."""
        return self.spec.allowed

    def accepts(self, value: float) -> bool:
        return self.spec.accepts(value)


def gain(
    *,
    lo: float,
    hi: float,
    unit: str,
    per_inertia: bool = False,
    why: str = "",
    valid=(0.0, GAIN_MAX),
    valid_lo_open: bool = False,
    default=dataclasses.MISSING,
):
    """A declared field (``hexajax.fields.Declared``: the range of values it accepts at all,
    ``valid``, its unit and meaning) that is a tunable gain (a traced pytree leaf) with its
    tuning range."""
    rng = Range(lo, hi, unit, per_inertia, why, tuple(valid), valid_lo_open)
    return dataclasses.field(default=default, metadata={SCHEMA_KEY: rng.spec, RANGE_KEY: rng})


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


def check_fields(obj) -> None:
    """Refuse (ValueError naming the field and its valid range) a declared gain of ``obj`` set
    to a plain number outside its valid range; called by the gains dataclasses' constructors.
    Arrays and traced values are left to the readers (jax rebuilds the dataclasses with tracers
    and placeholders while it transforms them)."""
    for f in dataclasses.fields(obj):
        rng = f.metadata.get(RANGE_KEY)
        value = getattr(obj, f.name, None)
        if rng is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        try:
            value_ok = rng.accepts(float(value))
        except OverflowError:  # an int beyond any float
            value_ok = False
        if not value_ok:
            raise ValueError(
                f"{type(obj).__name__}.{f.name}: must be {rng.allowed}, got {value!r:.40}"
            )
