"""Bounded parametrisation of the tuned gains: unconstrained z ↔ gains inside declared bounds.

Any gain a controller, its heave/yaw loops or the sensor processing declares with
``hexajax.tunable.gain`` can be free. Names are dotted: ``tdc.omega_n``, ``pid.angle_gain``
(the controller's own gains: its ``kind``), ``outer.climb_kp`` (heave/yaw loops),
``sensors.gyro_cutoff_hz`` (onboard processing; a scalar shared by the whole ensemble). A bare
name (``omega_n``) means the first of those three that declares it. The bounds, units and their
reasons are next to each gain's definition (``hexajax/control/*.py``, ``hexajax/sensors.py``);
``hexajax tune --list-gains`` prints them.

Each free gain g ∈ [lo, hi] is mapped log-uniformly through a sigmoid,
``g = s · lo · (hi/lo)^σ(z)``, with s the model's roll/pitch inertia for gains declared per
inertia (B̂⁻¹, PID gains) and 1 otherwise: every z is a valid gain, the optimiser never leaves
the bounds, a step in z is a relative change of g, and the same z means the same closed-loop
design on vehicles of different inertia (batch tuning). Sensor gains act only on members that
fly a sensor model (not ``ideal``).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from hexajax import tunable
from hexajax.sensors import Sensors
from hexajax.vehicle import VehicleParams

DEFAULT_FREE = ("omega_n", "zeta", "b_hat_inv")
SENSORS, OUTER = "sensors", "outer"


# Low-pass cutoffs [Hz]: above NYQUIST_FRACTION / dt the loop cannot run them (they are clipped
# there, and refused in a config), so their tuning range stops at that edge.
CUTOFFS = ("sensors.gyro_cutoff_hz", "px4.imu_gyro_cutoff", "px4.imu_dgyro_cutoff")


def catalogue(controller, dt: float | None = None) -> dict[str, tunable.Range]:
    """{canonical name: Range} of every gain ``controller`` and the sensor model declare; with
    the flight's ``dt``, the filter cutoffs' ranges end at the edge that control rate allows
    (``clamped`` says which)."""
    out = _declared(controller)
    for name, (rng, edge) in clamped(controller, dt).items():
        out[name] = dataclasses.replace(rng, hi=edge)
    return out


def clamped(controller, dt: float | None) -> dict[str, tuple[tunable.Range, float]]:
    """{cutoff name: (declared Range, the edge its tuning range is cut to)} at step ``dt``: the
    cutoffs whose declared upper bound the control rate cannot run."""
    if dt is None:
        return {}
    from hexajax.sensors import NYQUIST_FRACTION

    edge = math.floor(NYQUIST_FRACTION / dt * 1e4) / 1e4  # rounded down: never past the edge
    out = {}
    for name, rng in _declared(controller).items():
        if name in CUTOFFS and rng.hi > edge:
            if edge <= rng.lo:
                raise ValueError(
                    f"free: {name} cannot be tuned at dt = {dt:g} s: its range "
                    f"starts at {rng.lo:g} {rng.unit}, above the {edge:g} Hz "
                    "the loop can run"
                )
            out[name] = (rng, edge)
    return out


def _declared(controller) -> dict[str, tunable.Range]:
    out = {}
    overrides = getattr(controller, "range_overrides", {})  # a form's own ranges
    for path, rng in tunable.declared(controller.gains).items():
        if path in getattr(controller, "unused_gains", ()):
            continue
        name = path if path.startswith(OUTER + ".") else f"{controller.kind}.{path}"
        out[name] = overrides.get(path, rng)
    out |= {f"{SENSORS}.{p}": r for p, r in tunable.declared(Sensors()).items()}
    return out


def canonical(controller, name: str) -> str:
    """The dotted name of a free gain (bare names resolved: controller, outer, sensors)."""
    known = catalogue(controller)
    if name in known:
        return name
    if "." not in name:
        for prefix in (controller.kind, OUTER, SENSORS):
            if f"{prefix}.{name}" in known:
                return f"{prefix}.{name}"
    if name.split(".")[-1] in getattr(controller, "unused_gains", ()):
        raise ValueError(
            f"free: gain {name!r} is not read by this form of the "
            f"{controller.kind} controller (the INDI form reads it: --controller "
            f"indi); allowed: {', '.join(known)}"
        )
    raise ValueError(
        f"free: unknown gain {name!r} for the {controller.kind} controller; "
        f"allowed: {', '.join(known)}"
    )


def is_sensor(name: str) -> bool:
    return name.startswith(SENSORS + ".")


def gain_path(name: str) -> str:
    """Path inside the controller's gains pytree (outer.* keeps its prefix)."""
    return name if name.startswith(OUTER + ".") else name.split(".", 1)[1]


# A tuned gain this close to a bound of its range (a share of the log range; 2 %: ζ below 0.211
# in [0.2, 3]) is reported at that bound (REPORT.md, summary.json's "at_edge").
EDGE = 0.02


@dataclasses.dataclass(frozen=True)
class GainSpace:
    """The free gains and their bounds; z is a dict {canonical name: (width,) array}."""

    names: tuple[str, ...]
    lo: tuple  # per name: relative lower bounds, one per value (tuples keep the space
    hi: tuple  # hashable: it is a static argument of the compiled objective)
    per_inertia: tuple[bool, ...]
    inertia: tuple[float, float]  # the model's roll/pitch inertia (absolute bounds)

    @classmethod
    def for_controller(
        cls, controller, vehicle: VehicleParams, names=DEFAULT_FREE, dt: float | None = None
    ) -> GainSpace:
        """The space of ``names``; the flight's ``dt`` cuts the filter cutoffs' ranges to what
        its control rate runs (``catalogue``)."""
        names = tuple(canonical(controller, n) for n in names)
        if not names or len(set(names)) != len(names):
            raise ValueError(f"free: empty or repeated gain names {list(names)}")
        known = catalogue(controller, dt)
        lo, hi, rel = [], [], []
        for n in names:
            r = known[n]
            w = 1 if is_sensor(n) else int(np.size(tunable.get(controller.gains, gain_path(n))))
            lo.append((float(r.lo),) * w)
            hi.append((float(r.hi),) * w)
            rel.append(r.per_inertia)
        ixx, iyy = (float(x) for x in np.asarray(vehicle.inertia, dtype=float)[:2])
        inertia = (ixx, iyy)
        return cls(names, tuple(lo), tuple(hi), tuple(rel), inertia)

    @classmethod
    def for_vehicle(cls, vehicle: VehicleParams, names=DEFAULT_FREE, controller=None):
        """The space of ``names`` for the paper's TDC (or ``controller``) on ``vehicle``."""
        from hexajax.control import TDC

        return cls.for_controller(controller or TDC.paper(vehicle), vehicle, names)

    def width(self, name: str) -> int:
        return len(self.lo[self.names.index(name)])

    @property
    def size(self) -> int:
        return sum(len(lo) for lo in self.lo)

    def _scale(self, i: int, inertia=None):
        if not self.per_inertia[i]:
            return 1.0
        inertia = self.inertia if inertia is None else inertia
        return jnp.asarray(inertia)[..., : len(self.lo[i])]

    def at_edges(self, z: dict) -> dict[str, str]:
        """{name: "lower" | "upper" | "lower and upper"} of the free gains that ``z`` puts
        within ``EDGE`` of a bound of their tuning range (a share of its log scale; either axis
        of a roll/pitch pair): the search pressed against that bound, and the best gains may
        lie beyond it."""
        out = {}
        for name in self.names:
            u = np.asarray(jax.nn.sigmoid(np.asarray(z[name], dtype=float)))
            sides = [
                side for side, hit in (("lower", u < EDGE), ("upper", u > 1.0 - EDGE)) if hit.any()
            ]
            if sides:
                out[name] = " and ".join(sides)
        return out

    def range_text(self, name: str) -> str:
        """The tuning range of one free gain, as REPORT.md shows it: '0.5–12' (roll / pitch
        where they differ)."""
        texts = [f"{a:.3g}–{b:.3g}" for a, b in zip(*self.bounds(name))]
        return texts[0] if len(set(texts)) == 1 else " / ".join(texts)

    def bounds(self, name: str):
        """(lo, hi) arrays (width,) of one free gain, absolute for the model vehicle."""
        i = self.names.index(name)
        s = np.asarray(self._scale(i))
        return np.array(self.lo[i]) * s, np.array(self.hi[i]) * s

    def _value(self, z, i, inertia=None):
        log_lo, log_hi = np.log(self.lo[i]), np.log(self.hi[i])
        u = jax.nn.sigmoid(z[self.names[i]])
        return self._scale(i, inertia) * jnp.exp(log_lo + (log_hi - log_lo) * u)

    def to_gains(self, z: dict, base, inertia=None):
        """Gains pytree ``base`` with the free controller gains of z (traceable); ``inertia``
        (traced, batch tuning) replaces the model's for gains declared per inertia."""
        for i, n in enumerate(self.names):
            if not is_sensor(n):
                value = self._value(z, i, inertia)
                value = value[..., 0] if np.ndim(tunable.get(base, gain_path(n))) == 0 else value
                base = tunable.replace(base, gain_path(n), value)
        return base

    def to_sensors(self, z: dict, sensors):
        """The (member-stacked) Sensors with the free sensor gains of z, the same for every
        member (traceable); None stays None (no member flies a sensor model)."""
        from hexajax.sensors import with_values

        return with_values(
            sensors,
            {
                n.split(".", 1)[1]: self._value(z, i)[..., 0]
                for i, n in enumerate(self.names)
                if is_sensor(n)
            },
        )

    def with_sensors(self, z: dict, scenario):
        """``scenario`` (stacked or not) flying the free sensor gains of z (traceable)."""
        return dataclasses.replace(scenario, sensors=self.to_sensors(z, scenario.sensors))

    def sensor_values(self, z: dict) -> dict:
        """{free sensor gain: value} of z (host floats)."""
        return {
            n: float(np.asarray(self._value(z, i))[0])
            for i, n in enumerate(self.names)
            if is_sensor(n)
        }

    def values(self, z: dict) -> dict:
        """{free gain: host array (width,)} of z, for the model vehicle."""
        return {n: np.asarray(self._value(z, i), dtype=float) for i, n in enumerate(self.names)}

    def from_gains(self, gains, sensors: dict | None = None) -> dict:
        """z of a gains pytree and of the sensor gains' values ``sensors`` {name: value} (all
        strictly inside the bounds)."""
        z = {}
        for n in self.names:
            value = (sensors or {}).get(n) if is_sensor(n) else tunable.get(gains, gain_path(n))
            g = np.atleast_1d(np.asarray(value, dtype=float))
            lo, hi = self.bounds(n)
            if np.any(g <= lo) or np.any(g >= hi):
                raise ValueError(
                    f"{n}: starting value {g.tolist()} outside the open bounds "
                    f"({lo.tolist()}, {hi.tolist()})"
                )
            u = (np.log(g) - np.log(lo)) / (np.log(hi) - np.log(lo))
            z[n] = np.log(u) - np.log1p(-u)
        return z

    def flatten(self, z: dict):
        """(size,) vector of z (traceable)."""
        return jnp.concatenate([jnp.asarray(z[n]) for n in self.names], axis=-1)

    def unflatten(self, flat) -> dict:
        flat = jnp.asarray(flat)
        out, start = {}, 0
        for n in self.names:
            w = self.width(n)
            out[n] = flat[..., start : start + w]
            start += w
        return out


def inside(value, lo, hi, margin: float = 0.05):
    """``value`` moved into the open range (lo, hi): to ``margin`` of the log-range from the
    bound it lies beyond (a default start outside the tuning range, e.g. the paper's PID
    integral gain 0)."""
    v = np.atleast_1d(np.asarray(value, dtype=float))
    low = lo * (hi / lo) ** margin
    high = lo * (hi / lo) ** (1 - margin)
    v = np.where(v <= lo, low, np.where(v >= hi, high, v))
    return v if np.ndim(value) else v[0]
