"""Rotor fault detection and isolation (FDI) from the moment residual, on what the controllers see.

Each control period, with the measured body rates ω (the estimate, with sensors):

    τ_obs = Ĵ (ω_k − ω_{k−1}) / dt + ω × Ĵ ω          moment that acted over the last step
    τ_exp = M · ½ (Ω̂²_{k−1} + Ω̂²_k)                   moment the commanded rotors should give
    r     = low-pass(τ_obs − τ_exp)                    (``bandwidth``)

with Ĵ the model inertia, M the moment rows of Γ (``hexajax.vehicle.effectiveness_matrix``) and
Ω̂ a first-order model of the healthy motors driven by the rotor commands. A rotor i that
delivers δ_i less Ω² than commanded leaves r ≈ −m_i δ_i, so for every rotor the residual is
projected on its own column: the loss estimate δ_i = −m_iᵀ r / m_iᵀ m_i, as a fraction
η_i = δ_i / Ω̂_i² of what the rotor should give (1: dead, 2: reversed), and the share
ρ_i = |r + m_i δ_i|² / |r|² of the residual rotor i does not explain (on a hexacopter the six
columns are 60° apart in roll/pitch: a neighbour explains at most cos² 60° = 25 %).

Rotor i is isolated once η_i > ``threshold`` and ρ_i < ``isolation`` have held for ``persistence``
seconds while airborne above ``MIN_ALTITUDE`` and at least ``holdoff`` after the last isolation
(the allocator's reconfiguration, seen through sensor latency, looks like a fault of the rotor
opposite the one taken out); the decision is latched (the rotor is then commanded
off by the fault-aware allocator, ``hexajax.allocation.allocate_wls``), and at most n − 4 rotors
are isolated (fewer cannot carry the vehicle). Partial losses below the threshold (F2, F3) are
left to the attitude controller, as in the fault-unaware design.

The latch is a discrete decision: gradients do not flow through it (tune ``threshold`` and
``persistence`` with CMA-ES or random search, against a cost that counts false alarms,
``tuning.objective``). The rest of the step is smooth.
"""

from __future__ import annotations

import dataclasses
import functools

import jax.numpy as jnp

from hexajax import vec
from hexajax.fusion import share
from hexajax.pytree import Leaf, Scalar, pytree_dataclass
from hexajax.tunable import check_fields, gain
from hexajax.vehicle import VehicleParams, effectiveness_matrix

MIN_ALTITUDE = 1.0  # [m] the detector is armed above this (ground contact is no fault)
FLOOR = 0.05  # Ω̂² floor for η, as a fraction of Ω_max² (a rotor near idle tells nothing)
MIN_ROTORS = 4  # rotors left working, at least


@pytree_dataclass
class FDIGains:
    # Valid ranges: beyond them the detector never isolates (η <= 2, a reversed rotor; ρ <= 1;
    # a 0 rad/s residual filter never moves): detection silently off, not a design.
    # Defaults: a CMA-ES search over the default envelope with typical and harsh sensing
    # (experiments/fdi_envelope.py; docs/robust_tuning.md): no healthy rotor isolated in 512
    # held-out flights of tdc+fdi, indi+fdi or pid+fdi, where the former defaults (0.6, 0.1 s,
    # 20 rad/s, 0.3, 0.5 s) isolated one in 20 % of tdc+fdi flights (28 % with harsh sensing).
    threshold: float = gain(
        default=0.52,
        lo=0.2,
        hi=1.5,
        unit="-",
        valid=(0.0, 2.0),
        valid_lo_open=True,
        why="isolate a rotor that gives this fraction of its thrust less "
        "than commanded (1: dead, 2: reversed)",
    )
    persistence: float = gain(
        default=0.2,
        lo=0.02,
        hi=1.0,
        unit="s",
        valid=(0.0, 10.0),
        why="the condition must hold this long (false alarms vs delay)",
    )
    bandwidth: float = gain(
        default=34.0,
        lo=2.0,
        hi=100.0,
        unit="rad/s",
        valid_lo_open=True,
        why="residual low-pass: below the Nyquist rate, near the motors'",
    )
    isolation: float = gain(
        default=0.19,
        lo=0.05,
        hi=0.7,
        unit="-",
        valid=(0.0, 1.0),
        valid_lo_open=True,
        why="largest unexplained share of the residual; a neighbouring rotor's column leaves 0.75",
    )
    holdoff: float = gain(
        default=0.2,
        lo=0.05,
        hi=2.0,
        unit="s",
        valid=(0.0, 60.0),
        why="no new isolation this long after one: the allocator's "
        "reconfiguration, seen through sensor latency, looks like a fault",
    )

    def __post_init__(self):
        check_fields(self)


@pytree_dataclass
class FDICoefficients:
    """Per-rollout constants (``prepare``)."""

    columns: tuple  # n moment columns (3-tuples) [N m per rad²/s²]
    inertia: tuple  # model inertia (3,) [kg m²]
    lag: Leaf  # motor model step, 1 − exp(−ω_motor dt)
    smooth: Leaf  # residual filter step, 1 − exp(−bandwidth dt)
    floor: Scalar  # Ω̂² floor [rad²/s²]


@pytree_dataclass
class FDIMemory:
    rates: tuple  # body rates read at the previous step (3,) [rad/s]
    speed: tuple  # motor-model rotor speeds now (n,) [rad/s]
    speed_sq_prev: tuple  # motor-model Ω̂² at the previous step (n,)
    residual: tuple  # filtered moment residual (3,) [N m]
    timer: tuple  # how long each rotor's condition has held (n,) [s]
    isolated: tuple  # latched decisions (n,) bool
    quiet: Leaf  # time since the last isolation [s] (inf: none yet)


def prepare(g: FDIGains, model: VehicleParams, dt) -> FDICoefficients:
    gamma = effectiveness_matrix(model)
    n = model.n_rotors
    return FDICoefficients(
        columns=tuple(tuple(gamma[r, i] for r in (1, 2, 3)) for i in range(n)),
        inertia=tuple(model.inertia[i] for i in range(3)),
        lag=1.0 - jnp.exp(-model.motor_bandwidth * dt),
        smooth=1.0 - jnp.exp(-g.bandwidth * dt),
        floor=FLOOR * model.rotor_speed_max**2,
    )


def init_memory(body_rates: tuple, rotor_speed: tuple) -> FDIMemory:
    zero = jnp.zeros_like(body_rates[0])
    sq = tuple(w * w for w in rotor_speed)
    n = len(rotor_speed)
    return FDIMemory(
        tuple(body_rates),
        tuple(rotor_speed),
        sq,
        (zero,) * 3,
        (zero,) * n,
        (jnp.zeros((), bool),) * n,
        zero + jnp.inf,
    )


def detect(g: FDIGains, k: FDICoefficients, mem: FDIMemory, meas, dt) -> FDIMemory:
    """Update the residual and the decisions with this step's measurement (before allocation)."""
    w = meas.body_rates
    inertia = k.inertia
    momentum = tuple(j * x for j, x in zip(inertia, w))
    observed = vec.add(
        tuple(j * (x - x0) / dt for j, x, x0 in zip(inertia, w, mem.rates)), vec.cross(w, momentum)
    )
    sq_now = tuple(s * s for s in mem.speed)
    mean_sq = tuple(0.5 * (a + b) for a, b in zip(mem.speed_sq_prev, sq_now))
    expected = (0.0, 0.0, 0.0)
    for col, sq in zip(k.columns, mean_sq):
        expected = vec.add(expected, vec.scale(sq, col))
    raw = vec.sub(observed, expected)
    residual = tuple(r + k.smooth * (x - r) for r, x in zip(mem.residual, raw))
    # Each feeds every rotor's test: computed once (hexajax.fusion).
    residual, sq_now, mean_sq = share((residual, sq_now, mean_sq))
    energy = share(vec.dot(residual, residual) + 1e-30)

    armed = (meas.altitude > MIN_ALTITUDE) & (mem.quiet >= g.holdoff)
    room = sum(jnp.where(i, 0, 1) for i in mem.isolated) > MIN_ROTORS
    timer, isolated = [], []
    for col, sq, t_i, done in zip(k.columns, mean_sq, mem.timer, mem.isolated):
        norm = vec.dot(col, col)
        loss = -vec.dot(col, residual) / norm
        eta = loss / jnp.maximum(sq, k.floor)
        left = vec.add(residual, vec.scale(loss, col))
        unexplained = vec.dot(left, left) / energy
        holds = armed & ~done & (eta > g.threshold) & (unexplained < g.isolation)
        t_new = share(jnp.where(holds, t_i + dt, 0.0))
        timer.append(t_new)
        isolated.append(done | (room & (t_new >= g.persistence - 0.5 * dt)))
    # One new isolation per step: the largest timer wins a tie (two rotors at once would
    # otherwise overshoot the n − 4 limit).
    new = [i & ~d for i, d in zip(isolated, mem.isolated)]
    best = functools.reduce(jnp.maximum, [jnp.where(nw, t, -1.0) for nw, t in zip(new, timer)])
    taken = jnp.zeros((), bool)
    out = []
    for nw, t, d in zip(new, timer, mem.isolated):
        pick = nw & (t >= best) & ~taken
        taken = taken | pick
        out.append(d | pick)
    quiet = jnp.where(taken, 0.0, mem.quiet + dt)

    return FDIMemory(tuple(w), mem.speed, sq_now, residual, tuple(timer), tuple(out), quiet)


def advance(k: FDICoefficients, mem: FDIMemory, rotor_cmd: tuple) -> FDIMemory:
    """Drive the motor model with this step's rotor commands."""
    speed = tuple(s + k.lag * (c - s) for s, c in zip(mem.speed, rotor_cmd))
    return dataclasses.replace(mem, speed=speed)
