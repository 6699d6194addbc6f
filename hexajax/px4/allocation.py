"""PX4's multirotor control allocation (control_allocator module): the effectiveness matrix of
the rotor geometry ``CA_ROTOR{i}_PX/PY/KM``, its normalised pseudo-inverse, and the sequential
desaturation PX4 flies with airmode off (``MC_AIRMODE`` 0), in PX4's body frame (FRD).

- Effectiveness of rotor i (thrust axis −z, thrust coefficient ``CA_ROTOR{i}_CT``): torque
  ``ct (p × a) − ct km a`` and thrust ``ct a`` for a = (0, 0, −1); here the rows roll, pitch,
  yaw and thrust-z (thrust-x/y are zero for a multirotor).
- The mix is its pseudo-inverse, normalised as PX4 does: roll and pitch by
  √(max(‖m_roll‖², ‖m_pitch‖²) / (n/2)), yaw by the largest yaw entry, thrust by the mean
  norm of the rotors' thrust entries; entries below 1e-3 are set to 0.
- Desaturation: mix roll/pitch/thrust, reduce thrust only, then roll, then pitch; add yaw and
  desaturate it against a limit raised by 15 % of the range; reduce thrust only; clip to [0, 1].
  Each desaturation moves along the axis's mix column by the gain that brings the rotors
  furthest out of range back (rotors with a mix entry below 0.2 do not vote), then half the
  remaining gain; a thrust-only one does nothing if its gain would raise the collective.
- A motor PX4 knows has failed (``CA_FAILURE_MODE`` 1: the first failed motor) has its column
  of the effectiveness zeroed and the mix recomputed; the normalisation keeps the healthy one's
  scale (PX4 updates the scale on a configuration change only).

The allocator reports what it could not realise (``unallocated``): the rate controller stops
integrating toward it (PX4's saturation feedback).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from hexajax.pytree import Leaf, pytree_dataclass

YAW_MARGIN = 0.15  # PX4's MINIMUM_YAW_MARGIN
WEAK_ENTRY = 0.2  # rotors with a smaller mix entry do not vote in a desaturation
SMALL_ENTRY = 1e-3  # mix entries below this are set to 0
ACHIEVED = 1e-6  # ‖unallocated torque‖² below this: the torque set point is achieved


def effectiveness(px, py, km, ct=None) -> jnp.ndarray:
    """(4, n) rows roll, pitch, yaw, thrust-z of PX4's rotor effectiveness (FRD)."""
    px, py, km = (jnp.asarray(v) for v in (px, py, km))
    ct = jnp.ones_like(px) if ct is None else jnp.asarray(ct)
    # p × (0, 0, −1) = (−py, px, 0); the moment term −ct km a adds +ct km to yaw.
    return jnp.stack([-ct * py, ct * px, ct * km, -ct])


def _pinv(e):
    """Pseudo-inverse (n, 4) of a full-row-rank (4, n) effectiveness, by the normal equations
    (finite gradients, unlike an SVD with the repeated singular values of a symmetric frame)."""
    return e.T @ jnp.linalg.solve(e @ e.T, jnp.eye(e.shape[0], dtype=e.dtype))


def scales(e) -> jnp.ndarray:
    """PX4's normalisation (4,) of the mix of effectiveness ``e``: roll, pitch, yaw, thrust."""
    m = _pinv(jnp.asarray(e))
    n = m.shape[0]
    rp = jnp.sqrt(jnp.maximum(jnp.sum(m[:, 0] ** 2), jnp.sum(m[:, 1] ** 2)) / (n / 2.0))
    thrust = jnp.abs(m[:, 3])
    used = thrust > 1e-7
    t = jnp.sum(jnp.where(used, thrust, 0.0)) / jnp.maximum(jnp.sum(used), 1)
    return jnp.stack([rp, rp, jnp.max(m[:, 2]), t])


def mix(e, scale) -> jnp.ndarray:
    """(n, 4) normalised mix of effectiveness ``e`` (a failed rotor's column zeroed, or not)."""
    m = _pinv(jnp.asarray(e)) / scale[None, :]
    return jnp.where(jnp.abs(m) < SMALL_ENTRY, 0.0, m)


def without_first_failed(e, off) -> jnp.ndarray:
    """``e`` with the column of the first rotor in ``off`` (n bools) zeroed (CA_FAILURE_MODE 1)."""
    off = jnp.asarray(off, dtype=bool)
    first = off & (jnp.cumsum(off) == 1)
    return jnp.where(first[None, :], 0.0, e)


def _gain(v, u, hi):
    """The desaturation gain along ``v`` for rotor outputs ``u`` in [0, hi]."""
    votes = jnp.abs(v) >= WEAK_ENTRY
    safe_v = jnp.where(votes, v, 1.0)
    k = jnp.where(u < 0.0, (0.0 - u) / safe_v, jnp.where(u > hi, (hi - u) / safe_v, 0.0))
    k = jnp.where(votes, k, 0.0)
    return jnp.minimum(jnp.min(k), 0.0) + jnp.maximum(jnp.max(k), 0.0)


def _desaturate(u, v, hi=1.0, reduce_only=False):
    """Move ``u`` along ``v`` by the desaturation gain, then by half the gain that remains; with
    ``reduce_only`` (the thrust column, negative entries) nothing moves when the first gain is
    negative: it would raise the collective, which airmode off never does."""
    g = _gain(v, u, hi)
    moved = u + g * v
    moved = moved + 0.5 * _gain(v, moved, hi) * v
    return jnp.where(g < 0.0, u, moved) if reduce_only else moved


@pytree_dataclass
class Allocation:
    outputs: Leaf  # (n,) rotor outputs in [0, 1]
    saturated: Leaf  # some output was clipped
    unallocated: Leaf  # (3,) torque set point − realised torque (normalised, FRD)


def allocate(m, e, scale, torque, thrust_z) -> Allocation:
    """PX4's sequential desaturation of torque (3,) and thrust-z (normalised, FRD: −collective)
    with mix ``m`` (n, 4), effectiveness ``e`` (4, n) and normalisation ``scale`` (4,)."""
    u = m[:, 0] * torque[0] + m[:, 1] * torque[1] + m[:, 3] * thrust_z
    u = _desaturate(u, m[:, 3], reduce_only=True)
    u = _desaturate(u, m[:, 0])
    u = _desaturate(u, m[:, 1])
    u = u + m[:, 2] * torque[2]
    u = _desaturate(u, m[:, 2], hi=1.0 + YAW_MARGIN)
    u = _desaturate(u, m[:, 3], reduce_only=True)
    saturated = jnp.any((u < 0.0) | (u > 1.0))
    u = jnp.clip(u, 0.0, 1.0)
    realised = (e @ u) * scale
    return Allocation(u, saturated, torque - realised[:3])


def saturation_signs(unallocated) -> jnp.ndarray:
    """(3,) +1 / −1 where the allocator fell short of a positive / negative torque, else 0."""
    missed = jnp.sum(unallocated**2) >= ACHIEVED
    eps = float(np.finfo(np.float32).eps)
    sign = jnp.where(unallocated > eps, 1.0, jnp.where(unallocated < -eps, -1.0, 0.0))
    return jnp.where(missed, sign, 0.0)
