"""The model identification fits: hexajax's own vehicle (``dynamics.body_derivative``, the motor
lag of ``dynamics.motor_rate``, a rotor's health as the fault gain α of ``faults.motor_target``)
driven by logged rotor commands, with a command map and IMU biases around it.

Command map (PX4's ``THR_MDL_FAC`` form with an idle speed): a normalised command u ∈ [0, 1]
asks for the rotor speed ``Ω_max √(idle² + (1 − idle²)(f u² + (1 − f) u))``, so that the
thrust b Ω² is ``T_max (idle² + (1 − idle²)(f u² + (1 − f) u))``: PX4's thrust model
(f = THR_MDL_FAC) above an idle speed idle·Ω_max, and every quadratic thrust curve through
full thrust at u = 1 with non-negative coefficients (an affine PWM → speed map such as
Gazebo's among them).

The parameters are declared once (``PARAMETERS``): value range, unit, what the log must hold for
them to be identifiable. Fitting works in a bounded coordinate z: θ = lo + (hi − lo) σ(z), on a
log scale for the positive quantities that span decades.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from hexajax import integrators
from hexajax.dynamics import Body, body_derivative, hub_positions
from hexajax.faults import motor_target
from hexajax.pytree import Leaf
from hexajax.vehicle import VehicleParams


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One identified quantity: its bounds relative to the prior (``relative``: lo, hi are
    factors of the prior value) or absolute, its unit and meaning."""

    lo: float
    hi: float
    unit: str
    doc: str
    relative: bool = True
    log: bool = True  # fitted on a log scale (positive, spans decades)


PARAMETERS = {
    "thrust_coeff": Parameter(0.05, 20.0, "N s²", "b: rotor thrust b Ω² (with Ω_max held)"),
    "moment_coeff": Parameter(0.02, 50.0, "N m s²", "d: reaction torque d Ω²"),
    "command_idle": Parameter(
        0.0, 0.6, "-", "rotor speed at u = 0, as a fraction of Ω_max", relative=False, log=False
    ),
    "thr_mdl_fac": Parameter(
        0.0, 1.0, "-", "f: PX4's THR_MDL_FAC, thrust ∝ f u² + (1 − f) u", relative=False, log=False
    ),
    "command_delay": Parameter(
        0.0, 0.05, "s", "command to rotor delay (ESC, bus, logging)", relative=False, log=False
    ),
    "motor_bandwidth": Parameter(0.1, 10.0, "1/s", "1 / motor time constant (spin-up)"),
    "motor_spin_down_ratio": Parameter(0.1, 10.0, "-", "spin-down bandwidth / spin-up bandwidth"),
    "inertia_xx": Parameter(0.1, 10.0, "kg m²", "roll inertia"),
    "inertia_yy": Parameter(0.1, 10.0, "kg m²", "pitch inertia"),
    "inertia_zz": Parameter(0.1, 10.0, "kg m²", "yaw inertia"),
    # absolute: a prior of 0 (no drag) must not pin the range at 0
    "rotor_drag_coeff": Parameter(
        0.0, 1e-3, "N s/m per rad/s", "rotor H-force c_D", relative=False, log=False
    ),
    "rotor_speed_max": Parameter(0.3, 3.0, "rad/s", "Ω_max: rotor speed at u = 1"),
    # the spin-up reaction J_r Σ s_i Ω̇_i about z (and the gyroscopic moment), as hexajax's
    # dynamics fly it: on a small vehicle a yaw moment of the size of the drag torque's swings
    "rotor_inertia": Parameter(0.01, 100.0, "kg m²", "J_r: each rotor's spin inertia"),
    # The log's specific force can lag its gyro (an on-board accelerometer low-pass, the thrust's
    # inflow): one motor lag cannot fit both, and the rates' lag is the motors'.
    "accel_lag": Parameter(
        0.0, 0.1, "s", "first-order lag of the logged specific force", relative=False, log=False
    ),
    **{
        f"gyro_bias_{a}": Parameter(-0.2, 0.2, "rad/s", f"gyro bias, {a}", False, False)
        for a in "xyz"
    },
    **{
        f"accel_bias_{a}": Parameter(-2.0, 2.0, "m/s²", f"accelerometer bias, {a}", False, False)
        for a in "xyz"
    },
}
HEALTH = Parameter(0.05, 1.5, "-", "rotor effectiveness α (1 nominal, 0 dead)", False, False)


def names(n_rotors: int) -> tuple[str, ...]:
    return (*PARAMETERS, *(f"health_{i + 1}" for i in range(n_rotors)))


def declaration(name: str) -> Parameter:
    return HEALTH if name.startswith("health_") else PARAMETERS[name]


def prior(vehicle: VehicleParams) -> dict[str, float]:
    """Every parameter's value on ``vehicle`` (the prior; biases 0, healths 1)."""
    v = vehicle
    values = {k: float(getattr(v, k)) for k in PARAMETERS if hasattr(v, k)}
    inertia = np.asarray(v.inertia, float)
    values |= {"inertia_xx": inertia[0], "inertia_yy": inertia[1], "inertia_zz": inertia[2]}
    idle = float(v.rotor_speed_min / v.rotor_speed_max)
    values |= {"command_idle": idle, "thr_mdl_fac": 1.0, "command_delay": 0.0, "accel_lag": 0.0}
    values |= {k: 0.0 for k in PARAMETERS if "_bias_" in k}
    values |= {f"health_{i + 1}": 1.0 for i in range(v.n_rotors)}
    return values


def bounds(name: str, prior_value: float) -> tuple[float, float]:
    p = declaration(name)
    if not p.relative:
        return p.lo, p.hi
    scale = abs(prior_value) if prior_value else 1e-6
    return p.lo * scale, p.hi * scale


def to_z(name: str, value: float, lo: float, hi: float) -> float:
    """The bounded coordinate of ``value`` (clipped just inside the bounds)."""
    p = declaration(name)
    if p.log and lo > 0:
        value, lo, hi = np.log(value), np.log(lo), np.log(hi)
    s = np.clip((value - lo) / (hi - lo), 1e-6, 1 - 1e-6)
    return float(np.log(s / (1 - s)))


def from_z(name: str, z, lo: float, hi: float):
    p = declaration(name)
    s = jax.nn.sigmoid(z)
    if p.log and lo > 0:
        return jnp.exp(np.log(lo) + (np.log(hi) - np.log(lo)) * s)
    return lo + (hi - lo) * s


def vehicle_of(theta: dict, base: VehicleParams) -> VehicleParams:
    """``base`` with the identified quantities of ``theta`` (traced values allowed)."""
    inertia = jnp.stack([theta["inertia_xx"], theta["inertia_yy"], theta["inertia_zz"]])
    keys = (
        "thrust_coeff",
        "moment_coeff",
        "motor_bandwidth",
        "motor_spin_down_ratio",
        "rotor_drag_coeff",
        "rotor_speed_max",
        "rotor_inertia",
    )
    return base.replace(
        inertia=inertia,
        rotor_speed_min=theta["command_idle"] * theta["rotor_speed_max"],
        **{k: theta[k] for k in keys},
    )


def rotor_command(theta: dict, u):
    """Rotor speed [rad/s] a normalised command ``u`` asks for (the command map)."""
    f, idle2 = theta["thr_mdl_fac"], theta["command_idle"] ** 2
    u = jnp.clip(u, 0.0, 1.0)
    thrust = idle2 + (1.0 - idle2) * (f * u * u + (1.0 - f) * u)  # of the full thrust
    return theta["rotor_speed_max"] * jnp.sqrt(jnp.maximum(thrust, 0.0) + 1e-12)


def health(theta: dict, n: int) -> tuple:
    """The ``motor_target`` health of rotor effectivenesses α (no offset, design direction)."""
    return tuple(theta[f"health_{i + 1}"] for i in range(n)), (0.0,) * n, (1.0,) * n


def fix_gauge(theta: dict, n: int) -> dict:
    """``theta`` with the effectivenesses divided by their geometric mean: b and a common
    scale of every α enter as their product only, so the fit carries that scale in b."""
    h = jnp.stack([theta[f"health_{i + 1}"] for i in range(n)])
    h = h / jnp.exp(jnp.mean(jnp.log(h)))
    return theta | {f"health_{i + 1}": h[i] for i in range(n)}


@dataclasses.dataclass(frozen=True)
class Window:
    """A stretch of log to predict: ``command`` (P + L, n) from ``P`` samples of pre-roll before
    the window on; ``gyro0`` the gyro at the window's first sample; ``velocity`` (L, 3) body
    velocity (zeros when the log has none)."""

    command: Leaf
    gyro0: Leaf
    velocity: Leaf


jax.tree_util.register_dataclass(
    Window, data_fields=["command", "gyro0", "velocity"], meta_fields=[]
)


def check_linear_motor(vehicle: VehicleParams) -> None:
    """The fitted motor is a first-order lag: a prior with quadratic motor terms is refused."""
    from hexajax.errors import ConfigError

    if float(vehicle.motor_quadratic_up) or float(vehicle.motor_quadratic_down):
        raise ConfigError(
            "vehicle.motor_quadratic_up: identify fits a first-order motor lag (up and down); "
            "give motor_quadratic_up = motor_quadratic_down = 0"
        )


def rotor_speeds(theta: dict, base: VehicleParams, command, dt: float):
    """((m, n) rotor speeds, (m, n) the speeds they drive to) [rad/s] of the motor model driven
    by ``command`` (m, n), starting at the first command's steady state (``dynamics.motor_rate``
    without its quadratic terms, which identification does not fit: ``check_linear_motor``)."""
    v = vehicle_of(theta, base)
    n = base.n_rotors

    def target(row):
        speeds = tuple(rotor_command(theta, row))
        return jnp.stack(
            motor_target(health(theta, n), speeds, v.rotor_speed_min, v.rotor_speed_max)
        )

    # the delay as a fractional shift: linear interpolation keeps it differentiable
    at = jnp.arange(command.shape[0], dtype=command.dtype) - theta["command_delay"] / dt
    index = jnp.arange(command.shape[0], dtype=command.dtype)
    command = jax.vmap(lambda column: jnp.interp(at, index, column), 1, 1)(command)
    targets = jax.vmap(target)(command)

    def step(spin, aim):
        # dynamics.motor_rate's law with κ = 0, stepped exactly over the held command: stable
        # at any bandwidth × dt, where RK4 diverges once a fast spin-down meets a slow log
        up = (jnp.abs(aim) > jnp.abs(spin)) & (aim * spin >= 0.0)
        rate = jnp.where(up, v.motor_bandwidth, v.motor_bandwidth * v.motor_spin_down_ratio)
        return aim + (spin - aim) * jnp.exp(-rate * dt), spin

    _, spins = jax.lax.scan(step, targets[0], targets)
    return spins, targets


def rates(v: VehicleParams, hubs, omega, spin, velocity, aim=None):
    """(ω̇, specific force) of the body at rates ``omega`` (3,), rotor speeds ``spin`` (n,) and
    body velocity (3,): ``body_derivative`` at the level attitude (the IMU sees neither gravity's
    direction nor the position), the motors driving to ``aim`` (n,) (None: held)."""
    n = v.n_rotors
    body = Body(
        position=(0.0, 0.0, 0.0),
        velocity=tuple(velocity[i] for i in range(3)),
        quaternion=(1.0, 0.0, 0.0, 0.0),
        body_rates=tuple(omega[i] for i in range(3)),
        rotor_speed=tuple(spin[i] for i in range(n)),
    )
    aim = spin if aim is None else aim
    d = body_derivative(body, v, tuple(aim[i] for i in range(n)), (0.0, 0.0, 0.0), hubs)
    force = jnp.stack([d.velocity[0], d.velocity[1], d.velocity[2] + v.gravity])
    return jnp.stack(d.body_rates), force


def _biases(theta: dict, kind: str):
    return jnp.stack([theta[f"{kind}_bias_{a}"] for a in "xyz"])


def lagged(x, tau, dt: float):
    """(m, k) ``x`` through a first-order lag of ``tau`` [s] (0: ``x`` itself), from the steady
    state of its first row."""
    a = jnp.exp(-dt / jnp.maximum(tau, 1e-9))

    def step(y, row):
        y = a * y + (1.0 - a) * row
        return y, y

    return jax.lax.scan(step, x[0], x)[1]


def predict(theta: dict, base: VehicleParams, window: Window, dt: float, preroll: int):
    """(gyro, angular acceleration, accel (each (L, 3)), rotor speed (L, n)) over the window,
    from its commands and its first gyro sample alone: the motors from the pre-roll on, the
    body rates by RK4."""
    v = vehicle_of(theta, base)
    hubs = hub_positions(v)
    every_spin, every_aim = rotor_speeds(theta, base, window.command, dt)
    spins, aims = every_spin[preroll:], every_aim[preroll:]
    gyro_bias, accel_bias = _biases(theta, "gyro"), _biases(theta, "accel")
    omega0 = window.gyro0 - gyro_bias

    def step(omega, inputs):
        spin, aim, velocity = inputs

        def derivative(w):  # (ω̇, (ω̇, specific force)): the step's start wants both
            dot, force = rates(v, hubs, w, spin, velocity, aim)
            return dot, (dot, force)

        new, (dot, force) = integrators.rk4_with_output(derivative, omega, dt)
        return new, (omega, dot, force)

    inputs = (spins, aims, window.velocity)
    _, (omega, dot, force) = jax.lax.scan(step, omega0, inputs)
    # the accelerometer's lag runs from the pre-roll on (at the window's first rates and velocity)
    pre = jax.vmap(lambda s, a: rates(v, hubs, omega0, s, window.velocity[0], a)[1])(
        every_spin[:preroll], every_aim[:preroll]
    )
    force = lagged(jnp.concatenate([pre, force]), theta["accel_lag"], dt)[preroll:]
    return omega + gyro_bias[None, :], dot, force + accel_bias[None, :], spins


def angular_acceleration(theta: dict, base: VehicleParams, gyro, spins, velocity, aims, dt):
    """(m, 3) ω̇ and (m, 3) specific force (lagged by ``accel_lag`` as the log's) at logged rates
    and predicted rotor speeds driving to ``aims``."""
    v = vehicle_of(theta, base)
    hubs = hub_positions(v)
    bias = _biases(theta, "gyro")
    dot, force = jax.vmap(lambda w, s, u, a: rates(v, hubs, w - bias, s, u, a))(
        gyro, spins, velocity, aims
    )
    force = lagged(force, theta["accel_lag"], dt)
    return dot, force + _biases(theta, "accel")[None, :]
