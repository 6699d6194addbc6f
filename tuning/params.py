"""Bounded parametrisation of the TDC gains: unconstrained z ↔ gains inside documented bounds.

Each free gain g ∈ [lo, hi] (a (2,) [roll, pitch] array) is mapped log-uniformly through a
sigmoid, ``g = lo · (hi/lo)^σ(z)``, so every z is a valid gain, the optimiser never leaves the
bounds, and a step in z is a relative change of g.

Bounds (per axis):

- ``omega_n`` ∈ [0.5, 12] rad/s: the time-delay estimate assumes the closed loop slower than the
  actuators (20 rad/s motors); with ζ = 0.25 the quick training set already crashes at
  ω_n = 18 rad/s, and the cost has a cliff there (measured, see the tuning notes).
- ``tau`` ∈ [0.5, 100] rad/s: the pre-filter must stay well below the Nyquist rate π/dt.
- ``zeta`` ∈ [0.2, 3].
- ``b_hat_inv`` ∈ [0.1, 1.5] × the model inertia: the command-form TDC loop is stable for
  0 < B·B̂⁻¹ < 1.95 (README, tests/test_control.py), and 1.5 keeps B·B̂⁻¹ below that edge for a
  flown inertia down to 77 % of the model's.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from hexajax.control import TDCGains
from hexajax.vehicle import VehicleParams

BOUNDS = {  # name: (lo, hi, relative to the model inertia?)
    "omega_n": (0.5, 12.0, False),
    "zeta": (0.2, 3.0, False),
    "b_hat_inv": (0.1, 1.5, True),
    "tau": (0.5, 100.0, False),
}
DEFAULT_FREE = ("omega_n", "zeta", "b_hat_inv")


@dataclasses.dataclass(frozen=True)
class GainSpace:
    """The free gains and their bounds; z is a dict {name: (2,) array}."""

    names: tuple[str, ...]
    lo: tuple  # per name: (roll, pitch) lower bounds (tuples keep the space hashable: it is a
    hi: tuple  # static argument of the compiled objective)

    @classmethod
    def for_vehicle(cls, vehicle: VehicleParams, names=DEFAULT_FREE) -> GainSpace:
        names = tuple(names)
        unknown = [n for n in names if n not in BOUNDS]
        if unknown or not names or len(set(names)) != len(names):
            raise ValueError(
                f"free: unknown or repeated gain(s) {unknown or list(names)}; "
                f"allowed: {', '.join(BOUNDS)}"
            )
        inertia = np.asarray(vehicle.inertia, dtype=float)[:2]
        lo, hi = [], []
        for n in names:
            a, b, relative = BOUNDS[n]
            scale = inertia if relative else np.ones(2)
            lo.append(tuple(float(x) for x in a * scale))
            hi.append(tuple(float(x) for x in b * scale))
        return cls(names, tuple(lo), tuple(hi))

    def bounds(self, name: str):
        """(lo, hi) arrays (2,) of one free gain."""
        i = self.names.index(name)
        return np.array(self.lo[i]), np.array(self.hi[i])

    @property
    def size(self) -> int:
        return 2 * len(self.names)

    def to_gains(self, z: dict, base: TDCGains) -> TDCGains:
        """Gains for z (traceable); gains not free keep their ``base`` values."""
        values = {}
        for n in self.names:
            lo, hi = self.bounds(n)
            log_lo, log_hi = np.log(lo), np.log(hi)
            values[n] = jnp.exp(log_lo + (log_hi - log_lo) * jax.nn.sigmoid(z[n]))
        return dataclasses.replace(base, **values)

    def from_gains(self, gains: TDCGains) -> dict:
        """z of gains (which must lie strictly inside the bounds)."""
        z = {}
        for n in self.names:
            g = np.asarray(getattr(gains, n), dtype=float)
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
        """(2·len(names),) vector of z (traceable)."""
        return jnp.concatenate([jnp.asarray(z[n]) for n in self.names], axis=-1)

    def unflatten(self, flat) -> dict:
        flat = jnp.asarray(flat)
        return {n: flat[..., 2 * i : 2 * i + 2] for i, n in enumerate(self.names)}
