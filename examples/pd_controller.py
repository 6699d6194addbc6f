"""A user's own attitude controller, written against the public protocol only
(``hexajax.control.AttitudeController``, ``hexajax.pytree``): an inertia-scaled PD law on
Euler angles and Euler rates,

    u = Î (k_p (θ_c − θ) − k_d θ̇)      [N m],  Î the model's roll/pitch inertia,

with the shared heave/yaw loops. It flies wherever TDC and PID fly (simulate, ensembles, and
its gains are differentiable: ``tests/test_examples.py`` tunes k_d by gradient descent).

    import jax
    import hexajax as hj
    from examples.pd_controller import PD
    scenario = hj.Scenario.paper(duration=15)  # wind with turbulence: the flight takes a key
    traj = hj.simulate(hj.VehicleParams.default(), PD.default(), scenario, jax.random.PRNGKey(0))
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from hexajax.control import OuterGains
from hexajax.control.measurement import roll_pitch
from hexajax.pytree import pytree_dataclass


@pytree_dataclass
class PDGains:
    k_p: jnp.ndarray  # (2,) [1/s²] roll, pitch
    k_d: jnp.ndarray  # (2,) [1/s]
    outer: OuterGains = dataclasses.field(default_factory=OuterGains)


@pytree_dataclass
class PDCoefficients:
    inertia: jnp.ndarray  # (2,) model Ixx, Iyy [kg m²], from prepare


@pytree_dataclass
class PDMemory:
    """A PD law keeps nothing between steps (a pytree all the same)."""


@pytree_dataclass
class PD:
    gains: PDGains

    kind = "pd"

    @classmethod
    def default(cls) -> PD:
        return cls(PDGains(k_p=np.array([4.0, 4.0]), k_d=np.array([3.0, 3.0])))

    def prepare(self, model, dt) -> PDCoefficients:
        return PDCoefficients(inertia=jnp.asarray(model.inertia)[:2])

    def init_memory(self, meas, cmd) -> PDMemory:
        return PDMemory()

    def attitude(self, memory, coeffs: PDCoefficients, meas, cmd, dt):
        g = self.gains
        error = jnp.stack([cmd.roll, cmd.pitch]) - roll_pitch(meas.euler)
        return memory, coeffs.inertia * (g.k_p * error - g.k_d * roll_pitch(meas.euler_rate))

    def record(self, memory, demand):
        return memory
