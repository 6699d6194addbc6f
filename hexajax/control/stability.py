"""The TDC's discrete stability range in B·B̂⁻¹ on a scalar pitch loop (docs/physics.md §8):
θ̈ = B·a, ȧ = λ(u − a) (the model's first-order motors, zero-order-hold discretisation: e^{A dt}
exact, the input map a 200-point midpoint sum),
flown by the controller's own code, with the sensor chain of ``hexajax.sensors`` in front of it
(measurement delay, gyro low-pass on the rate) and an ESC delay behind it.

    growth = scalar_loop_growth(1.0, measurement_delay=1)   # > 1: unstable
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from hexajax import sensors
from hexajax.control.measurement import Command, Measurement
from hexajax.control.tdc import TDC, TDCGains
from hexajax.vehicle import VehicleParams


def _discretise(b_true, lam, dt):
    a = jnp.array([[0.0, 1.0, 0.0], [0.0, 0.0, b_true], [0.0, 0.0, -lam]])
    phi = jax.scipy.linalg.expm(a * dt)
    # Zero-order-hold input map ∫ e^{Aτ} dτ · b (A is singular: midpoint sum of 200 sub-steps).
    sub = jax.scipy.linalg.expm(a * dt / 200)
    half = jax.scipy.linalg.expm(a * dt / 400)
    gamma = (
        sum(jnp.linalg.matrix_power(sub, k) for k in range(200))
        @ half
        @ jnp.array([0.0, 0.0, lam * dt / 200])
    )
    return phi, gamma


def scalar_loop_growth(
    ratio: float,
    delayed_input: str = "command",
    accel_filter: bool = False,
    measurement_delay: int = 0,
    actuator_delay: int = 0,
    gyro_cutoff_hz: float = 0.0,
    dt: float = 0.01,
    n_steps: int = 3000,
    vehicle: VehicleParams | None = None,
) -> float:
    """max |θ̇| over the last 500 steps / the initial 0.1 rad/s (< 1: stable) of the pitch loop
    with B·B̂⁻¹ = ``ratio`` (ω_n = 0.5, ζ = 0.9, B̂⁻¹ = I_y)."""
    v = vehicle or VehicleParams.default()
    inertia = float(v.inertia[1])
    phi, gamma = _discretise(ratio / inertia, float(v.motor_bandwidth), dt)
    gains = TDCGains(
        omega_n=np.array([0.5, 0.5]),
        zeta=np.array([0.9, 0.9]),
        b_hat_inv=np.array([float(v.inertia[0]), inertia]),
        tau=np.array([50.0, 50.0]),
    )
    tdc = TDC(gains, accel_filter=accel_filter, delayed_input=delayed_input)
    filt = sensors.prepare(sensors.Sensors(gyro_cutoff_hz=gyro_cutoff_hz), dt)
    zero = jnp.zeros(())
    cmd = Command(zero, zero, zero, zero)

    def meas(angle, rate):
        return Measurement(
            (zero, angle, zero), (zero, rate, zero), (zero, rate, zero), zero, zero, zero + 1.0
        )

    def step(carry, _):
        x, mem, seen, sent, fstate = carry
        fstate, rate = sensors._filter(filt, fstate, x[1])
        rate = jnp.where(filt.on, rate, x[1])
        seen = jnp.concatenate([jnp.stack([x[0], rate])[None], seen[:-1]])
        mem, demand = tdc.attitude(mem, coeffs, meas(*seen[measurement_delay]), cmd, dt)
        mem = tdc.record(mem, demand)
        sent = jnp.concatenate([demand[1][None], sent[:-1]])
        x = phi @ x + gamma * sent[actuator_delay]
        return (x, mem, seen, sent, fstate), jnp.abs(x[1])

    x0 = jnp.array([0.0, 0.1, 0.0])
    coeffs = tdc.prepare(v, dt)
    seen = jnp.tile(jnp.array([0.0, 0.1]), (measurement_delay + 1, 1))
    sent = jnp.zeros(actuator_delay + 1)
    carry = (
        x0,
        tdc.init_memory(meas(zero, zero + 0.1), cmd),
        seen,
        sent,
        sensors._filter_at_rest(filt, zero + 0.1),
    )
    _, rates = jax.lax.scan(step, carry, None, length=n_steps)
    return float(jnp.max(rates[-500:])) / 0.1


def stability_edge(ratios=None, **options) -> float:
    """The first ratio of ``ratios`` (default 0.05 … 20, log-spaced) at which the loop is
    unstable (inf: none)."""
    ratios = np.geomspace(0.05, 20.0, 40) if ratios is None else ratios
    for r in ratios:
        if scalar_loop_growth(float(r), **options) >= 1.0:
            return float(r)
    return float("inf")


# Measured edges of B·B̂⁻¹ on the scalar loop above with the sensor presets' latency
# (docs/physics.md §8, tests/test_sensors.py): (delayed_input, accel_filter) ->
# {(measurement_delay, actuator_delay) [steps]: edge}.
LATENCY_EDGES = {
    ("command", False): {(0, 0): 1.95, (1, 1): 0.35, (2, 2): 0.25},
    ("actuator_model", False): {(1, 1): 2.5, (2, 2): 1.75},
    ("actuator_model", True): {(1, 1): 3.0, (2, 2): 2.0},
}


WELL_BEYOND = 1.5  # × the edge at which latency_warning speaks


def latency_warning(controller, vehicle: VehicleParams, sensors) -> str | None:
    """One line when a TDC's B̂⁻¹ puts its loop at or beyond the stable edge of this sensing's
    latency (LATENCY_EDGES), where its flights diverge whatever the faults; else None."""
    if getattr(controller, "kind", None) != "tdc":
        return None
    edges = LATENCY_EDGES.get((controller.delayed_input, bool(controller.accel_filter)), {})
    delays = (
        (0, 0)
        if sensors is None or bool(np.all(np.asarray(sensors.truth)))
        else (int(np.max(sensors.measurement_delay)), int(np.max(sensors.actuator_delay)))
    )
    edge = edges.get(delays)
    if edge is None:
        return None
    ratio = float(np.max(np.asarray(controller.gains.b_hat_inv) / np.asarray(vehicle.inertia[:2])))
    # The edges were measured at ω_n 0.5, ζ 0.9; tuned gains fly somewhat past them (robust TDC
    # gains at 0.30 fly 299 of 304 harsh flights, docs/robust_tuning.md), so only a loop well
    # beyond its edge is called out: the paper's B̂⁻¹ = Î sits at ×2.9 (typical) and ×4 (harsh).
    if ratio < WELL_BEYOND * edge:
        return None
    return (
        f"warning: B·B̂⁻¹ = {ratio:.2f} is well beyond the TDC's stable edge {edge:g} for "
        f"this sensing's latency (docs/physics.md §8): expect it to diverge before any "
        f"fault; set tdc.b_hat_inv below {edge:g} × the inertia, or tune with these sensors"
    )
