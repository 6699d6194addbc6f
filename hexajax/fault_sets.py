"""Fault sets written as short strings, for configs, tables and sweeps.

One fault is ``KIND:ROTOR[:VALUE][:incipient]`` (rotors 1-based):

- ``F1:3``        rotor 3 dead (α = 0)
- ``F2:4:0.5``    rotor 4 degraded to α = 0.5 (``F2:4:0.5:incipient``: at INCIPIENT_RATE)
- ``F3:2:-0.1``   rotor 2 with a thrust offset of −0.1 Ω_max² (α = 1)
- ``F4:5``        rotor 5 turning the wrong way

Several faults are joined by ``+`` (``F1:3+F1:1``); they start ``spacing`` seconds apart, in
the order written. ``none`` is the healthy vehicle. In a pattern for ``expand``, ``*`` as the
rotor stands for every rotor: ``F1:*`` is the six single F1 faults, ``F1:*+F1:*`` the fifteen
pairs of distinct rotors, ``F2:*:0.5`` rotor by rotor at α = 0.5.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import numpy as np

from hexajax.faults import ABRUPT, INCIPIENT_RATE, Faults

KINDS = ("F1", "F2", "F3", "F4")
NONE = "none"
MAX_FAULTS = 12  # faults in one set (each is a scan input of every member)


class FaultSpecError(ValueError):
    """A fault string that cannot be read; the message names the string and the rule."""


def _fail(spec: str, why: str):
    raise FaultSpecError(
        f"fault {spec!r}: {why} (form KIND:ROTOR[:VALUE][:incipient], KIND one of "
        f"{', '.join(KINDS)}, faults joined by '+', or 'none')"
    )


def _one(spec: str, n_rotors: int) -> dict:
    parts = spec.strip().split(":")
    kind = parts[0].upper()
    if kind not in KINDS or len(parts) < 2:
        _fail(spec, "unknown kind" if kind not in KINDS else "missing rotor")
    incipient = parts[-1].lower() == "incipient"
    if incipient:
        parts = parts[:-1]
    try:
        rotor = int(parts[1])
    except ValueError:
        _fail(spec, "rotor must be an integer")
    if not 1 <= rotor <= n_rotors:
        _fail(spec, f"rotor must be 1..{n_rotors}, got {rotor}")
    needs_value = kind in ("F2", "F3")
    if len(parts) != (3 if needs_value else 2):
        _fail(spec, f"{kind} takes {'one value' if needs_value else 'no value'}")
    value = None
    if needs_value:
        try:
            value = float(parts[2])
        except ValueError:
            _fail(spec, "value must be a number")
    entry = dict(
        motor=rotor,
        alpha=0.0,
        offset=0.0,
        reversed=False,
        rate=INCIPIENT_RATE if incipient else ABRUPT,
    )
    if kind == "F2":
        assert value is not None  # needs_value
        if not 0.0 <= value <= 1.0:
            _fail(spec, f"α must be in [0, 1], got {value!r}")
        entry["alpha"] = value
    elif kind == "F3":
        assert value is not None
        if not -1.0 <= value <= 0.0:
            _fail(spec, f"offset must be in [-1, 0], got {value!r}")
        entry.update(alpha=1.0, offset=value)
    elif kind == "F4":
        entry.update(alpha=1.0, reversed=True)
    return entry


def parse(spec: str, n_rotors: int = 6) -> list[dict]:
    """Fault entries (dicts for ``Faults.make``, without onsets) of one fault-set string."""
    if not isinstance(spec, str) or not spec.strip():
        raise FaultSpecError(f"fault {spec!r}: expected a non-empty string such as 'F1:3'")
    if spec.strip().lower() == NONE:
        return []
    parts = spec.split("+")
    if len(parts) > MAX_FAULTS:
        _fail(spec, f"at most {MAX_FAULTS} faults in one set, got {len(parts)}")
    if any(part.strip().lower() == NONE for part in parts):
        _fail(spec, "'none' cannot be combined with other faults")
    return [_one(part, n_rotors) for part in parts]


@dataclasses.dataclass(frozen=True)
class FaultSet:
    """A fault-set string parsed once: its entries (dicts for ``Faults.make``, without onsets),
    and what tables, plans and the controllability index ask of it."""

    spec: str
    n_rotors: int
    entries: tuple

    @classmethod
    def parse(cls, spec: str, n_rotors: int = 6) -> FaultSet:
        """One-line FaultSpecError if ``spec`` cannot be read (cached: parsed once)."""
        if not isinstance(spec, str):
            parse(spec, n_rotors)  # raises the FaultSpecError that says so
        return _parsed(spec, n_rotors)

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def rotors(self) -> tuple[int, ...]:
        """The (1-based) rotors it touches, in order."""
        return tuple(e["motor"] for e in self.entries)

    @property
    def canonical(self) -> str:
        """The one spelling of this fault set ("f1:01" and "F1:1" are both "F1:1")."""
        if not self.entries:
            return NONE
        return "+".join(_spell(kind, e) for kind, e in zip(self.kinds, self.entries))

    @property
    def kinds(self) -> tuple[str, ...]:
        """F1..F4 of each fault, in order."""
        return tuple(
            "F4"
            if e["reversed"]
            else "F3"
            if e["offset"] < 0
            else "F1"
            if e["alpha"] == 0
            else "F2"
            for e in self.entries
        )

    @property
    def fault_class(self) -> str:
        """'none', or the kinds with counts, e.g. '1×F1', '2×F1', '1×F1+1×F2'."""
        kinds = self.kinds
        if not kinds:
            return NONE
        return "+".join(f"{kinds.count(k)}×{k}" for k in sorted(set(kinds)))

    def to_faults(self, onset: float, spacing: float = 1.0, size: int | None = None) -> Faults:
        """``Faults`` with the k-th fault at ``onset + k·spacing``, padded with inactive
        entries to ``size`` (so that sets of different lengths share an ensemble)."""
        entries = [dict(e, onset=onset + k * spacing) for k, e in enumerate(self.entries)]
        size = max(size or 0, len(entries), 1)
        entries += [dict(motor=1, onset=math.inf)] * (size - len(entries))
        return Faults.make(entries)

    def final_health(self) -> np.ndarray:
        """Rotor thrust capacity η (fraction of the healthy maximum) once every fault has fully
        developed, for the controllability index. A reversed rotor (F4) counts as η = 0: the
        index does not model negative thrust, so for F4 it is an optimistic bound."""
        eta = np.ones(self.n_rotors)
        for e in self.entries:
            i = e["motor"] - 1
            eta[i] = 0.0 if e["reversed"] else max(eta[i] * e["alpha"] + e["offset"], 0.0)
        return eta


def _spell(kind: str, e: dict) -> str:
    value = {"F2": f":{e['alpha']:g}", "F3": f":{e['offset']:g}"}.get(kind, "")
    tail = ":incipient" if e["rate"] == INCIPIENT_RATE else ""
    return f"{kind}:{e['motor']}{value}{tail}"


@functools.lru_cache(maxsize=4096)
def _parsed(spec, n_rotors) -> FaultSet:
    return FaultSet(spec.strip(), n_rotors, tuple(parse(spec, n_rotors)))


def to_faults(
    spec: str, onset: float, spacing: float = 1.0, size: int | None = None, n_rotors: int = 6
) -> Faults:
    """``FaultSet.to_faults`` of a fault-set string."""
    return FaultSet.parse(spec, n_rotors).to_faults(onset, spacing, size)


def final_health(spec: str, n_rotors: int = 6) -> np.ndarray:
    """``FaultSet.final_health`` of a fault-set string."""
    return FaultSet.parse(spec, n_rotors).final_health()


def single(kind: str = "F1", n_rotors: int = 6, value: float | None = None) -> list[str]:
    """One fault of ``kind`` on each rotor in turn."""
    tail = "" if value is None else f":{value:g}"
    return [f"{kind}:{i}{tail}" for i in range(1, n_rotors + 1)]


def double(kind: str = "F1", n_rotors: int = 6) -> list[str]:
    """Every unordered pair of rotors with a ``kind`` fault each (15 for a hexacopter)."""
    return [f"{kind}:{i}+{kind}:{j}" for i, j in itertools.combinations(range(1, n_rotors + 1), 2)]


def rotors(spec: str, n_rotors: int = 6) -> tuple[int, ...]:
    """The (1-based) rotors a fault set touches, in order."""
    return FaultSet.parse(spec, n_rotors).rotors


def expand(pattern: str, n_rotors: int = 6) -> list[str]:
    """The fault sets of a pattern (see the module docstring), each in its canonical spelling;
    a plain fault set is itself. Wildcard faults take distinct rotors; wildcards of the same
    fault (``F1:*+F1:*``) take each unordered combination once, different ones
    (``F1:*+F2:*:0.5``) every ordered assignment."""
    if not isinstance(pattern, str) or "*" not in pattern:
        return [FaultSet.parse(pattern, n_rotors).canonical]
    parts = [p.strip() for p in pattern.split("+")]
    wild, fixed = [], set()
    for i, part in enumerate(parts):
        if part.lower() == NONE:
            _fail(pattern, "'none' cannot be combined with other faults")
        if part.split(":")[1:2] == ["*"] and part.count("*") == 1:
            _one(part.replace(":*", ":1", 1), n_rotors)  # the rest of the fault is valid
            wild.append(i)
        elif "*" in part:
            _fail(pattern, "'*' may only stand for a rotor")
        else:
            fixed.add(_one(part, n_rotors)["motor"])
    free = [r for r in range(1, n_rotors + 1) if r not in fixed]
    out, seen = [], set()
    for rotors in itertools.permutations(free, len(wild)):
        # identical wildcard faults are interchangeable: one assignment per rotor multiset
        key = tuple(sorted((parts[i].upper(), r) for i, r in zip(wild, rotors)))
        if key in seen:
            continue
        seen.add(key)
        filled = list(parts)
        for i, rotor in zip(wild, rotors):
            filled[i] = parts[i].replace(":*", f":{rotor}", 1)
        out.append(FaultSet.parse("+".join(filled), n_rotors).canonical)
    if not out:
        _fail(pattern, f"needs {len(wild)} distinct free rotors of {n_rotors}")
    return out
