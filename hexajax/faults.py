"""Rotor faults F1–F4 (eq. 10–11, docs/physics.md §6).

A fault acts on the motor drive, i.e. on the "torque" μ of eq. (10): the motor drives the rotor
towards ``Ω_target² = α(t) Ω_cmd² + offset · Ω_max²`` (clipped at 0 and Ω_max²), with sign −1
when the rotor is reversed (F4). In steady state the rotor's thrust and torque are then
``α · nominal + offset``, which is eq. (10); a dead rotor (F1) spins down with the motor lag.

Degradation profile after onset t0 (decided here, the paper gives none):

    α(t) = 1                                   for t ≤ t0
    α(t) = α_f + (1 − α_f) exp(−a (t − t0))   for t > t0

``a = inf`` is the abrupt (step) fault; a small ``a`` is incipient. The paper's incipient F2 uses
``a = 0.5 1/s`` here (α within 5 % of its final value 6 s after onset).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from hexajax.numerics import safe_sqrt
from hexajax.pytree import Leaf, Scalar, pytree_dataclass

ABRUPT = math.inf
INCIPIENT_RATE = 0.5  # [1/s] evolution rate of the paper's incipient fault


@pytree_dataclass
class Faults:
    """A fault schedule: k entries, each on one rotor (shape (k,) arrays).

    motor: rotor index (0-based); onset [s]; alpha: final gain α_f ∈ [0, 1]; rate: evolution
    rate a [1/s] (inf = abrupt); offset: F3 offset as a fraction of Ω_max² (≤ 0);
    reversed: 1.0 where the rotor turns the wrong way after onset (F4).
    An entry with onset = inf never fires (used to pad ensembles to a common k).
    """

    motor: Leaf
    onset: Leaf
    alpha: Leaf
    rate: Leaf
    offset: Leaf
    reversed: Leaf

    @classmethod
    def none(cls, k: int = 1) -> Faults:
        """k inactive entries."""
        return cls.make([dict(motor=1, onset=math.inf)] * k)

    @classmethod
    def make(cls, entries: list[dict]) -> Faults:
        """Build from dicts with keys motor (1-based), onset, alpha, rate, offset, reversed.

        Defaults: alpha 0 (F1), rate abrupt, offset 0, not reversed.
        """
        if not entries:
            return cls.none()
        cols: dict[str, list] = {
            k: [] for k in ("motor", "onset", "alpha", "rate", "offset", "reversed")
        }
        for e in entries:
            cols["motor"].append(int(e["motor"]) - 1)
            cols["onset"].append(float(e.get("onset", 0.0)))
            cols["alpha"].append(float(e.get("alpha", 0.0)))
            cols["rate"].append(float(e.get("rate", ABRUPT)))
            cols["offset"].append(float(e.get("offset", 0.0)))
            cols["reversed"].append(1.0 if e.get("reversed", False) else 0.0)
        return cls(
            motor=np.array(cols["motor"], dtype=np.int32),
            **{k: np.array(v, dtype=float) for k, v in cols.items() if k != "motor"},
        )

    @classmethod
    def paper(cls) -> Faults:
        """The paper's §4 sequence: motor 3 F1 at 10 s, motor 1 F1 at 20 s (abrupt), motor 4 F2
        α = 0.5 at 30 s (incipient)."""
        return cls.make(
            [
                dict(motor=3, onset=10.0, alpha=0.0, rate=ABRUPT),
                dict(motor=1, onset=20.0, alpha=0.0, rate=ABRUPT),
                dict(motor=4, onset=30.0, alpha=0.5, rate=INCIPIENT_RATE),
            ]
        )

    @property
    def size(self) -> int:
        return int(np.shape(self.onset)[-1])


def fault_gain(t, onset, alpha, rate):
    """α(t) of the documented profile; elementwise over fault entries."""
    started = t > onset
    elapsed = jnp.where(started, t - onset, 1.0)  # 1.0 keeps inf·0 out of the dead branch
    decay = jnp.where(started, jnp.exp(-rate * elapsed), 1.0)
    return alpha + (1.0 - alpha) * decay


def rotor_health(faults: Faults, t, n_rotors: int):
    """Per-rotor (gain α, offset, reversal sign) at time t, combining all entries: n-tuples.

    Gains of several entries on one rotor multiply, offsets add.
    """
    gain: list[Scalar] = [1.0] * n_rotors
    offset: list[Scalar] = [0.0] * n_rotors
    sign: list[Scalar] = [1.0] * n_rotors
    for f in range(faults.size):
        motor, onset = faults.motor[f], faults.onset[f]
        g = fault_gain(t, onset, faults.alpha[f], faults.rate[f])
        active = t > onset
        flip = active & (faults.reversed[f] > 0.5)
        for i in range(n_rotors):
            here = motor == i
            gain[i] = gain[i] * jnp.where(here, g, 1.0)
            offset[i] = offset[i] + jnp.where(here & active, faults.offset[f], 0.0)
            sign[i] = sign[i] * jnp.where(here & flip, -1.0, 1.0)
    return tuple(gain), tuple(offset), tuple(sign)


def healthy(n_rotors: int) -> tuple:
    """``rotor_health`` of n rotors without faults."""
    return (1.0,) * n_rotors, (0.0,) * n_rotors, (1.0,) * n_rotors


def motor_target(health: tuple, rotor_command: tuple, rotor_speed_min, rotor_speed_max) -> tuple:
    """Rotor-speed targets [rad/s] the motors drive towards, for commands [rad/s]; ``health`` is
    ``rotor_health(faults, t, n)`` (or ``healthy(n)``).

    The one speed rule (docs/physics.md §6): an ESC takes a command in its design direction
    within [rotor_speed_min, rotor_speed_max] and clips anything outside (a negative command is
    Ω_min, never a reversal); the fault then acts on that drive, so a dead rotor stops below
    Ω_min and only a reversed rotor (F4) turns the other way.
    """
    gains, offsets, signs = health
    top = rotor_speed_max**2
    targets = []
    for c, g, o, s in zip(rotor_command, gains, offsets, signs):
        c = jnp.clip(c, rotor_speed_min, rotor_speed_max)
        targets.append(s * safe_sqrt(jnp.clip(g * c * c + o * top, 0.0, top)))
    return tuple(targets)
