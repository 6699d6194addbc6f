"""What a controller adds around its attitude law, chosen per controller (static: each choice
compiles its own step): the allocator, fault detection and isolation, and position hold.

A controller spec names the attitude law and its features, ``KIND[+FEATURE...]``:

    tdc           the paper's TDC with the fault-unaware, yaw-first clipping allocator
    tdc+wls       the constrained allocator (hexajax.allocation: redistributes, keeps yaw last)
    tdc+fdi       FDI (hexajax.control.fdi) + the fault-aware constrained allocator
    pid+fdi+hold  ... and position hold (hexajax.control.position)

``fdi`` implies ``wls`` (the clipping allocator cannot take a rotor out). Specs that name one
controller (``tdc+hold+fdi``, ``tdc+wls+fdi+hold``) have one canonical form, ``tdc+fdi+hold``
(``canonical``): what tables, reports and gains files call it.
"""

from __future__ import annotations

import dataclasses

from hexajax.modes import ALLOCATORS, AllocatorName

FEATURES = ("wls", "fdi", "hold")


@dataclasses.dataclass(frozen=True)
class Features:
    allocator: AllocatorName = "clip"
    fdi: bool = False
    hold: bool = False

    def __post_init__(self):
        if self.allocator not in ALLOCATORS:
            raise ValueError(
                f"allocator: unknown {self.allocator!r}; allowed: {', '.join(ALLOCATORS)}"
            )
        if self.fdi and self.allocator != "wls":
            raise ValueError(
                "fdi: needs the wls allocator (the clip allocator cannot take a rotor out)"
            )

    @property
    def suffix(self) -> str:
        """'+fdi+hold' etc. (empty for the paper's setting)."""
        parts = [
            "fdi" if self.fdi else "wls" if self.allocator == "wls" else "",
            "hold" if self.hold else "",
        ]
        return "".join(f"+{p}" for p in parts if p)

    @property
    def unused_gains(self) -> tuple[str, ...]:
        """Gain paths these features leave unread (outer.fdi.*, outer.position.*)."""
        from hexajax.control.outer import OuterGains
        from hexajax.tunable import declared

        paths = declared(OuterGains(), "outer.")
        skip = ([] if self.fdi else ["outer.fdi."]) + ([] if self.hold else ["outer.position."])
        return tuple(p for p in paths if any(p.startswith(s) for s in skip))


def parse(spec: str) -> tuple[str, Features]:
    """('tdc', Features(...)) of 'tdc+fdi+hold'; a ValueError names the unknown part."""
    kind, *extras = str(spec).split("+")
    unknown = [e for e in extras if e not in FEATURES]
    if unknown:
        raise ValueError(
            f"unknown feature {unknown[0]!r} in {spec!r}; allowed: KIND[+{'][+'.join(FEATURES)}]"
        )
    twice = [e for e in FEATURES if extras.count(e) > 1]
    if twice:
        raise ValueError(f"feature {twice[0]!r} given twice in {spec!r}")
    wls = "wls" in extras or "fdi" in extras
    return kind, Features("wls" if wls else "clip", "fdi" in extras, "hold" in extras)


def canonical(kind: str, features: Features) -> str:
    """The one spelling of a controller: its kind, then fdi (or wls), then hold."""
    return kind + features.suffix


SPEC_ACCEPTED = "tdc | indi | pid | px4, each with optional +wls +fdi +hold"


def parse_spec(table, key, where, spec=None) -> str:
    """A declared field's controller spec (hexajax.fields ``parse``), checked, as given."""
    check_spec(table[key], f"{where}{key}")
    return table[key]


def check_spec(spec, key: str = "controller") -> tuple[str, Features]:
    """``parse`` for user input: a ConfigError naming ``key`` and the allowed values."""
    from hexajax.control import KINDS
    from hexajax.errors import ConfigError

    allowed = f"{' | '.join(KINDS)}, each with optional +{' +'.join(FEATURES)} (e.g. tdc+fdi)"
    if not isinstance(spec, str):
        raise ConfigError(f"{key}: expected a controller name; allowed: {allowed}")
    try:
        kind, features = parse(spec)
    except ValueError as e:
        raise ConfigError(f"{key}: {e}") from None
    if kind not in KINDS:
        raise ConfigError(f"{key}: unknown controller {kind!r}; allowed: {allowed}")
    return kind, features


@dataclasses.dataclass(frozen=True)
class Spec:
    """A controller spec parsed once: its attitude law (``kind``) and ``features``; ``str`` is
    its canonical spelling, what tables, reports and gains files name."""

    kind: str
    features: Features = Features()

    @classmethod
    def read(cls, text, key: str = "controller") -> Spec:
        """The spec of user input ``text`` (``check_spec``'s one-line errors naming ``key``)."""
        return cls(*check_spec(text, key))

    def __str__(self) -> str:
        return canonical(self.kind, self.features)
