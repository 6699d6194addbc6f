"""An independent plain-NumPy float64 implementation of hexajax's closed loop, written from the
documented equations (README "Modelling choices", docs/physics.md), not from the JAX code.

Calm air (no wind), TDC in its command form with the paper's structure, cascaded heave/yaw PI,
pseudo-inverse allocation that gives up yaw first, first-order motors with faults F1–F4, 6-DOF
rigid body with gyroscopic, spin-up, rotor-drag, rolling-moment and airframe-drag terms, RK4
with the inputs held over a step. Every array has a leading member axis (N,), so the same code is
the "NumPy batched" baseline (N members at once) and, called with N = 1 in a Python loop, the
"per-member loop" baseline. No crash handling: it is meant for flights that stay up.

Used as a correctness oracle (tests/test_reference.py) and as the speed baseline of the
benchmark suite.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class Vehicle:
    mass: float = 1.53
    inertia: tuple = (0.0348, 0.0459, 0.0977)
    arm_length: float = 0.215
    hub_height: float = 0.0
    b: float = 8.54858e-6  # thrust coefficient [N s²]
    d: float = 1.3678e-7  # drag-torque coefficient [N m s²]
    rotor_inertia: float = 4.3e-6
    motor_bandwidth: float = 20.0
    omega_min: float = 0.0
    omega_max: float = 937.0
    gravity: float = 9.81
    rotor_drag: float = 8.064e-5
    rolling_moment: float = 1e-6
    body_drag: float = 1.0
    body_area: float = 0.03
    air_density: float = 1.225
    arm_angles: np.ndarray = dataclasses.field(
        default_factory=lambda: np.radians(np.arange(6) * 60.0)
    )
    spin_signs: np.ndarray = dataclasses.field(
        default_factory=lambda: np.array([1.0, -1, 1, -1, 1, -1])
    )

    @classmethod
    def from_hexajax(cls, v) -> Vehicle:
        """Copy the parameter values of a hexajax VehicleParams (values only, no code)."""
        return cls(
            mass=float(v.mass),
            inertia=tuple(float(x) for x in np.asarray(v.inertia)),
            arm_length=float(v.arm_length),
            hub_height=float(v.rotor_hub_height),
            b=float(v.thrust_coeff),
            d=float(v.moment_coeff),
            rotor_inertia=float(v.rotor_inertia),
            motor_bandwidth=float(v.motor_bandwidth),
            omega_min=float(v.rotor_speed_min),
            omega_max=float(v.rotor_speed_max),
            gravity=float(v.gravity),
            rotor_drag=float(v.rotor_drag_coeff),
            rolling_moment=float(v.rolling_moment_coeff),
            body_drag=float(v.body_drag_coeff),
            body_area=float(v.body_area),
            air_density=float(v.air_density),
            arm_angles=np.asarray(v.arm_angles, float),
            spin_signs=np.asarray(v.spin_signs, float),
        )

    def hubs(self):
        a = self.arm_angles
        return np.stack(
            [
                self.arm_length * np.cos(a),
                self.arm_length * np.sin(a),
                np.full_like(a, self.hub_height),
            ],
            axis=1,
        )

    def gamma(self):
        a, b = self.arm_angles, self.b
        return np.stack(
            [
                np.full_like(a, b),
                self.arm_length * b * np.sin(a),
                -self.arm_length * b * np.cos(a),
                self.d * self.spin_signs,
            ]
        )


@dataclasses.dataclass
class Gains:
    omega_n: np.ndarray  # (2,) roll, pitch
    zeta: np.ndarray
    b_hat_inv: np.ndarray
    tau: np.ndarray
    altitude_kp: float = 1.0
    climb_rate_max: float = 2.0
    climb_kp: float = 4.0
    climb_ki: float = 2.0
    yaw_kp: float = 1.5
    yaw_rate_max: float = 2.0
    yaw_rate_kp: float = 3.0
    yaw_rate_ki: float = 1.0


def rotation(q):
    """(N, 3, 3) body→inertial of quaternions (N, 4) [w, x, y, z]."""
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def euler(q):
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1 + 1e-7, 1 - 1e-7))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def euler_rates(angles, omega):
    """ZYX Euler-angle rates from body rates."""
    phi, theta = angles[:, 0], angles[:, 1]
    p, q, r = omega.T
    return np.stack(
        [
            p + (q * np.sin(phi) + r * np.cos(phi)) * np.tan(theta),
            q * np.cos(phi) - r * np.sin(phi),
            (q * np.sin(phi) + r * np.cos(phi)) / np.cos(theta),
        ],
        axis=1,
    )


def derivative(veh: Vehicle, pos, vel, q, omega, spin, target):
    """Time derivatives of (position, velocity, quaternion, body rates, rotor speeds), calm air."""
    R = rotation(q)
    va = np.einsum("nji,nj->ni", R, vel)  # body-frame air velocity (calm: w = 0)
    hubs = veh.hubs()
    mag = np.abs(spin)
    thrust = veh.b * spin * mag  # (N, n)
    p, qq, r = omega.T
    hvx = va[:, :1] + qq[:, None] * hubs[:, 2] - r[:, None] * hubs[:, 1]
    hvy = va[:, 1:2] + r[:, None] * hubs[:, 0] - p[:, None] * hubs[:, 2]
    dx, dy = -veh.rotor_drag * mag * hvx, -veh.rotor_drag * mag * hvy
    roll_m = veh.rolling_moment * veh.spin_signs * spin  # turns with the spin direction (§4)
    force = np.stack([dx.sum(1), dy.sum(1), thrust.sum(1)], axis=1)
    m = np.stack(
        [
            (hubs[:, 1] * thrust - hubs[:, 2] * dy + roll_m * hvx).sum(1),
            (-hubs[:, 0] * thrust + hubs[:, 2] * dx + roll_m * hvy).sum(1),
            (veh.d / veh.b * veh.spin_signs * thrust + hubs[:, 0] * dy - hubs[:, 1] * dx).sum(1),
        ],
        axis=1,
    )
    speed = np.sqrt(np.sum(va * va, axis=1, keepdims=True) + 1e-18)
    force = force - 0.5 * veh.air_density * veh.body_drag * veh.body_area * speed * va
    acc = np.einsum("nij,nj->ni", R, force) / veh.mass - np.array([0.0, 0.0, veh.gravity])
    # Rotors turn about −s_i ẑ: h = −J_r Ω_G ẑ; −ω × h and −ḣ (docs/physics.md §2).
    spin_dot = veh.motor_bandwidth * (target - spin)
    omega_g = spin @ veh.spin_signs
    m[:, 0] += veh.rotor_inertia * omega_g * qq
    m[:, 1] -= veh.rotor_inertia * omega_g * p
    m[:, 2] += veh.rotor_inertia * (spin_dot @ veh.spin_signs)
    inertia = np.array(veh.inertia)
    omega_dot = (m - np.cross(omega, omega * inertia)) / inertia
    w, x, y, z = q.T
    q_dot = 0.5 * np.stack(
        [
            -x * p - y * qq - z * r,
            w * p + y * r - z * qq,
            w * qq - x * r + z * p,
            w * r + x * qq - y * p,
        ],
        axis=1,
    )
    return vel, acc, q_dot, omega_dot, spin_dot


def rk4(veh, state, target, dt):
    def add(s, k, h):
        return tuple(a + h * b for a, b in zip(s, k))

    k1 = derivative(veh, *state, target)
    k2 = derivative(veh, *add(state, k1, dt / 2), target)
    k3 = derivative(veh, *add(state, k2, dt / 2), target)
    k4 = derivative(veh, *add(state, k3, dt), target)
    new = tuple(
        s + dt / 6 * (a + 2 * b + 2 * c + d) for s, a, b, c, d in zip(state, k1, k2, k3, k4)
    )
    pos, vel, q, omega, spin = new
    return pos, vel, q / np.linalg.norm(q, axis=1, keepdims=True), omega, spin


def allocate(veh: Vehicle, pinv, wrench):
    """Rotor speed commands (N, n): yaw scaled down first, then per-rotor clipping."""
    base = wrench[:, :3] @ pinv[:, :3].T
    yaw = wrench[:, 3:4] * pinv[:, 3]
    lo, hi = veh.omega_min**2, veh.omega_max**2
    room = np.where(yaw > 0, hi - base, lo - base)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.abs(yaw) > 1e-9, room / yaw, np.inf)
    s = np.clip(np.minimum(1.0, ratio.min(axis=1)), 0.0, 1.0)
    squared = np.clip(base + s[:, None] * yaw, lo, hi)
    return np.where(squared > 1e-12, np.sqrt(np.maximum(squared, 1e-12)), 0.0)


def fault_health(faults, t, n):
    """Per-rotor gain, offset and sign at time t. ``faults``: list (length N) of lists of dicts
    (motor 1-based, onset, alpha, rate, offset, reversed)."""
    N = len(faults)
    gain, offset, sign = np.ones((N, n)), np.zeros((N, n)), np.ones((N, n))
    for i, entries in enumerate(faults):
        for e in entries:
            if t > e["onset"]:
                j = e["motor"] - 1
                decay = np.exp(-e["rate"] * (t - e["onset"])) if np.isfinite(e["rate"]) else 0.0
                gain[i, j] *= e["alpha"] + (1 - e["alpha"]) * decay
                offset[i, j] += e["offset"]
                sign[i, j] *= -1.0 if e["reversed"] else 1.0
    return gain, offset, sign


def simulate(veh: Vehicle, gains: Gains, faults, commands, duration, dt=0.01, altitude=10.0):
    """Fly N members (len(faults)) from hover at ``altitude``. ``commands(t)`` → (N, 4)
    [altitude, roll, pitch, yaw]. Returns a dict of (steps + 1, N, ...) arrays: position,
    euler, body_rates, rotor_speed."""
    N, n = len(faults), len(veh.arm_angles)
    gamma = veh.gamma()
    pinv = gamma.T @ np.linalg.inv(gamma @ gamma.T)
    moment_limit = 0.5 * np.abs(gamma[1:3]).sum(axis=1) * veh.omega_max**2
    hover = np.sqrt(veh.mass * veh.gravity / (n * veh.b))
    pos = np.tile([0.0, 0.0, altitude], (N, 1))
    vel, omega = np.zeros((N, 3)), np.zeros((N, 3))
    q = np.tile([1.0, 0, 0, 0], (N, 1))
    spin = np.full((N, n), hover)
    g = gains
    cmd0 = commands(0.0)
    filtered = cmd0[:, 1:3].copy()
    rate_prev = euler_rates(euler(q), omega)[:, :2]
    u_prev = np.zeros((N, 2))
    climb_int, yaw_int = np.zeros(N), np.zeros(N)
    c_cmd = 1 - np.exp(-np.asarray(g.tau) * dt)
    inertia = np.array(veh.inertia)
    out = {k: [] for k in ("position", "euler", "body_rates", "rotor_speed")}
    steps = int(round(duration / dt))
    for k in range(steps + 1):
        angles = euler(q)
        for key, val in (
            ("position", pos),
            ("euler", angles),
            ("body_rates", omega),
            ("rotor_speed", spin),
        ):
            out[key].append(val.copy())
        if k == steps:
            break
        t = k * dt
        cmd = commands(t)
        # TDC, command form: u = u(t−L) + B̂⁻¹ [−θ̈_est + ω_n²(θ_d − θ) − 2ζω_n θ̇]
        rates = euler_rates(angles, omega)[:, :2]
        filtered = filtered + c_cmd * (cmd[:, 1:3] - filtered)
        accel = (rates - rate_prev) / dt
        wn = np.asarray(g.omega_n)
        desired = wn**2 * (filtered - angles[:, :2]) - 2 * np.asarray(g.zeta) * wn * rates
        moments = u_prev + np.asarray(g.b_hat_inv) * (desired - accel)
        rate_prev = rates
        # heave: altitude → climb-rate command → PI → thrust with tilt compensation
        climb_cmd = np.clip(
            g.altitude_kp * (cmd[:, 0] - pos[:, 2]), -g.climb_rate_max, g.climb_rate_max
        )
        climb_err = climb_cmd - vel[:, 2]
        i_max = 4.0 / max(g.climb_ki, 1e-6)
        climb_int = np.clip(climb_int + climb_err * dt, -i_max, i_max)
        cos_tilt = 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)
        thrust = (
            veh.mass
            * (veh.gravity + g.climb_kp * climb_err + g.climb_ki * climb_int)
            / (np.maximum(cos_tilt, 0.5))
        )
        # yaw: heading → yaw-rate command → PI on r
        heading_err = np.mod(cmd[:, 3] - angles[:, 2] + np.pi, 2 * np.pi) - np.pi
        rate_cmd = np.clip(g.yaw_kp * heading_err, -g.yaw_rate_max, g.yaw_rate_max)
        rate_err = rate_cmd - omega[:, 2]
        y_max = 2.0 / max(g.yaw_rate_ki, 1e-6)
        yaw_int = np.clip(yaw_int + rate_err * dt, -y_max, y_max)
        yaw_m = inertia[2] * (g.yaw_rate_kp * rate_err + g.yaw_rate_ki * yaw_int)
        rotor_cmd = allocate(veh, pinv, np.column_stack([thrust, moments, yaw_m]))
        u_prev = np.clip(moments, -moment_limit, moment_limit)
        gain, off, sign = fault_health(faults, t, n)
        top = veh.omega_max**2
        sq = np.clip(gain * rotor_cmd**2 + off * top, 0.0, top)
        target = sign * np.where(sq > 1e-12, np.sqrt(np.maximum(sq, 1e-12)), 0.0)
        pos, vel, q, omega, spin = rk4(veh, (pos, vel, q, omega, spin), target, dt)
    return {k: np.stack(v) for k, v in out.items()}
