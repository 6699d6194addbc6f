"""Sensors, onboard estimation and latency: what the controllers read instead of the truth
(docs/physics.md §11).

Hardware, drawn inside the scan from the flight's key (deterministic per key and step):

- gyroscope: white noise of density σ_g [rad/s/√Hz], a turn-on bias (one draw per flight, σ
  [rad/s]), a bias random walk [rad/s²/√Hz] (stepped at the last step of each block of 100
  control steps: piecewise constant, its variance σ² t exact at the block ends — it changes far
  slower than anything the loop resolves, and a draw per step cost 6 % of the throughput), and
  vibration: white noise of σ_v [rad/s] at hover
  rotor speed, scaled by mean Ω² / Ω_hover² (the imbalance forces that shake an airframe grow as
  m e Ω²);
- accelerometer: white noise [m/s²/√Hz], turn-on bias [m/s²], vibration as for the gyro; it
  measures the specific force over the previous step, (Δv/dt + g ẑ) in the body frame;
- barometer: white noise [m] and a bias random walk [m/√s] (per block, as the gyro's);
- latency: the controllers read the estimate of ``measurement_delay`` steps ago; the motors get
  the rotor commands of ``actuator_delay`` steps ago (ESC latency). Both are traced values up to
  the static ``max_delay``.

Noise is defined at the control rate (one sample per step, σ per sample = density·√(1/dt)): the
IMU's own higher sample rate and anti-alias filtering are folded into the densities and the
vibration level.

Onboard software (the autopilot's, shared by every controller):

- a gyro low-pass before the controllers: a second-order Butterworth biquad (bilinear transform
  with pre-warping, as PX4's ``LowPassFilter2p``) or a first-order filter, cutoff [Hz] traced
  (0: no filter);
- a Mahony complementary filter: gyro integration corrected by the accelerometer's gravity
  direction, ``ω = ω_gyro − b̂ + k_p e``, ``ḃ̂ = −k_i e``, ``e = â × v̂`` (Mahony, Hamel & Pflimlin,
  IEEE TAC 53(5), 2008), with ``v̂ = R̂ᵀ (g ẑ + â_I)``: the expected specific force, where
  ``â_I`` is the inertial acceleration from GNSS velocity (PX4 attitude_estimator_q's
  ATT_ACC_COMP, ArduPilot DCM's GPS acceleration correction), modelled as the true acceleration
  through a first-order low-pass of ``aiding_bandwidth`` (its noise is not modelled; 0: no
  aiding, and the drag a wind puts on the airframe then tilts the estimate by a_drag / g);
- altitude and climb rate: a second-order complementary filter of the barometer and the vertical
  specific force (gains 2ω_h and ω_h², ``altitude_bandwidth`` ω_h [rad/s]).

``truth = 1`` (the ``ideal`` preset) hands the controllers the true state, exactly: the same
values as a flight without a sensor model (``Scenario.sensors = None``), in the same compiled
function as every other preset. Presets and their sources: ``PRESETS`` below and
docs/physics.md §11.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from hexajax import fields, filters, vec
from hexajax.control.measurement import Measurement, measure, measure_from
from hexajax.errors import ConfigError
from hexajax.fusion import share
from hexajax.modes import GYRO_FILTERS, GyroFilter
from hexajax.numerics import safe_sqrt
from hexajax.pytree import Leaf, Scalar, pytree_dataclass, stack, static_field
from hexajax.rotation import euler_components
from hexajax.tunable import gain

N_SENSOR_NOISE = 7  # normals per step: gyro (3), accelerometer (3), baro
N_WALK_NOISE = 4  # per block of steps: gyro bias walk (3), baro bias walk
MAX_DELAY = 2  # [steps] default static bound of both latencies (harsh's); a larger max_delay
# recompiles, and every step copies the buffers (PERF_NOTES entry 28: ≈ 12 % of the step)
NYQUIST_FRACTION = 0.45  # a gyro cutoff above this fraction of the control rate is refused


def _spec(hi: float, unit: str, doc: str):
    """A sensor quantity from 0 (off) to ``hi`` (an int ``hi``: a count of steps)."""
    return fields.declared(0.0, 0.0, hi, unit, doc, integer=isinstance(hi, int))


@pytree_dataclass
class Sensors:
    """The sensor suite and onboard estimator of a flight (every field a traced scalar but the
    two static ones). Build one with ``Sensors.preset(name)``."""

    truth: float = _spec(1.0, "", "a switch: 1 the controllers read the true state, 0 sensors")
    gyro_noise: float = _spec(0.1, "rad/s/√Hz", "gyro white noise density")
    gyro_bias: float = _spec(1.0, "rad/s", "gyro turn-on bias σ")
    gyro_walk: float = _spec(0.1, "rad/s²/√Hz", "gyro bias random walk")
    gyro_vibration: float = _spec(2.0, "rad/s", "gyro vibration σ at hover rotor speed")
    accel_noise: float = _spec(1.0, "m/s²/√Hz", "accelerometer white noise density")
    accel_bias: float = _spec(5.0, "m/s²", "accelerometer turn-on bias σ")
    accel_vibration: float = _spec(50.0, "m/s²", "accelerometer vibration σ at hover speed")
    baro_noise: float = _spec(10.0, "m", "barometer σ per sample")
    baro_walk: float = _spec(1.0, "m/√s", "barometer bias random walk")
    measurement_delay: float = _spec(MAX_DELAY, "control steps", "rounded, ≤ max_delay")
    actuator_delay: float = _spec(MAX_DELAY, "control steps", "rounded, ≤ max_delay")
    # The onboard processing's gains (tunable, hexajax.tunable); 0 switches a filter off.
    gyro_cutoff_hz: float = gain(
        default=0.0,
        lo=5.0,
        hi=45.0,
        unit="Hz",  # valid to 1000: checked against dt
        why="gyro low-pass cutoff: below 5 Hz its lag alone destabilises the TDC; 45 Hz is the "
        "0.45/dt the biquad allows at dt = 0.01 s (clipped there at a larger dt)",
    )
    attitude_kp: float = gain(
        default=0.2,
        lo=0.02,
        hi=5.0,
        unit="rad/s",
        valid=(0.0, 20.0),
        why="Mahony accelerometer (proportional) weight",
    )
    attitude_ki: float = gain(
        default=0.01,
        lo=1e-4,
        hi=0.5,
        unit="1/s",
        valid=(0.0, 5.0),
        why="Mahony integral (gyro bias) gain (k_i < k_p²/4 keeps the "
        "loop overdamped: not enforced)",
    )
    altitude_bandwidth: float = gain(
        default=1.0,
        lo=0.1,
        hi=10.0,
        unit="rad/s",
        valid=(0.05, 20.0),
        why="baro/accelerometer complementary filter, below the heave loop's 4 rad/s ×2.5",
    )
    aiding_bandwidth: float = gain(
        default=2.0,
        lo=0.2,
        hi=20.0,
        unit="rad/s",
        valid=(0.0, 50.0),
        why="GNSS acceleration low-pass; 0 (no aiding) is not reachable by tuning",
    )
    max_delay: int = static_field(default=MAX_DELAY)
    gyro_filter: GyroFilter = static_field(default="biquad")

    def __post_init__(self):
        if self.gyro_filter not in GYRO_FILTERS:
            raise ValueError(
                f"sensors.gyro_filter: unknown {self.gyro_filter!r}; allowed: "
                f"{', '.join(GYRO_FILTERS)}"
            )

    @classmethod
    def preset(cls, name: str) -> Sensors:
        if name not in PRESETS:
            raise ValueError(f"sensors: unknown preset {name!r}; allowed: {', '.join(PRESETS)}")
        return PRESETS[name]


# Sources (docs/physics.md §11 has the quotations):
# - IMU white noise, bias walk and turn-on bias: PX4 SITL's gazebo IMU plugin, which models an
#   ADIS16448 (PX4-SITL_gazebo-classic include/gazebo_imu_plugin.h, also its Typhoon H480
#   hexacopter model): gyroscope 3.394e-4 rad/s/√Hz, random walk 3.8785e-5 rad/s²/√Hz, turn-on
#   bias σ 0.0087 rad/s; accelerometer 0.004 m/s²/√Hz, turn-on bias σ 0.196 m/s².
# - Vibration (typical): the noise PX4's EKF2 assumes for the IMU in flight at its 100 Hz
#   prediction rate (EKF2_PREDICT_US = 10000), EKF2_GYR_NOISE = 0.015 rad/s and EKF2_ACC_NOISE =
#   0.35 m/s² (ArduPilot's EKF3 defaults are the same): flight-tuned totals, vibration included.
# - harsh: 4 × the typical vibration and 2 × the datasheet terms — a poorly isolated airframe
#   (ArduPilot "Measuring Vibration": below 15 m/s² is normal on an IRIS, 30 acceptable, above
#   60 "nearly always" a problem: a factor of 4 spans normal to problem).
# - Barometer: MS5611-01BA03 datasheet resolution 0.012 mbar RMS at OSR 4096 ≈ 0.1 m (PX4 SITL:
#   1 Pa ≈ 0.08 m); harsh 0.5 m (prop wash). Drift 0.01 / 0.05 m/√s: hexajax's choice (SITL's
#   default drift is 0).
# - Latency: one 10 ms step of estimator/filter delay (PX4's filter tuning guide: a 30 Hz gyro
#   filter alone delays about 8 ms) and one of ESC command latency (400 Hz PWM, plus 5.4 ms
#   through Pixhawk's IO chip); harsh: two and two.
# - Estimator gains: k_p = 0.2 as ArduPilot's AHRS_RP_P and PX4's ATT_W_ACC; k_i = 0.01 of the
#   order of ArduPilot DCM's 0.0087; GNSS acceleration aiding on (PX4 ATT_ACC_COMP), 2 rad/s
#   (hexajax's choice: a 5–10 Hz GNSS velocity differentiated and smoothed). Gyro low-pass:
#   30 Hz, PX4's IMU_GYRO_CUTOFF default of PR #11950 (below the 45 Hz this 100 Hz loop allows).
_TYPICAL = Sensors(
    gyro_noise=3.394e-4,
    gyro_bias=0.0087,
    gyro_walk=3.8785e-5,
    gyro_vibration=0.015,
    accel_noise=0.004,
    accel_bias=0.196,
    accel_vibration=0.35,
    baro_noise=0.1,
    baro_walk=0.01,
    measurement_delay=1.0,
    actuator_delay=1.0,
    attitude_kp=0.2,
    attitude_ki=0.01,
    altitude_bandwidth=1.0,
    gyro_cutoff_hz=30.0,
)
PRESETS: dict[str, Sensors] = {
    "ideal": Sensors(truth=1.0),
    "typical": _TYPICAL,
    "harsh": dataclasses.replace(  # the typical estimator on a worse airframe
        _TYPICAL,
        gyro_noise=6.788e-4,
        gyro_bias=0.0174,
        gyro_walk=7.757e-5,
        gyro_vibration=0.06,
        accel_noise=0.008,
        accel_bias=0.392,
        accel_vibration=1.4,
        baro_noise=0.5,
        baro_walk=0.05,
        measurement_delay=2.0,
        actuator_delay=2.0,
    ),
}
PRESET_NAMES = tuple(PRESETS)  # mildest first
# The fields that scale a random draw (init_state's turn-on biases, sense's noise, walks and
# vibration); the rest is deterministic. hexajax.handling zeroes these for its handling flight.
RANDOM_FIELDS = (
    "gyro_noise",
    "gyro_bias",
    "gyro_walk",
    "gyro_vibration",
    "accel_noise",
    "accel_bias",
    "accel_vibration",
    "baro_noise",
    "baro_walk",
)


def sensors_table(s: Sensors | None) -> dict:
    """The sensor model as plain JSON (for metrics.json); None: the true state."""
    if s is None:
        return {"preset": "ideal"}
    values = {f.name: getattr(s, f.name) for f in dataclasses.fields(s)}
    named = next((n for n in PRESET_NAMES if Sensors.preset(n) == s), None)
    return {
        "preset": named or "custom",
        **{k: v if isinstance(v, str) else float(v) for k, v in values.items()},
    }


def read_presets(table, key, path, default) -> tuple[str, ...]:
    """A config list of distinct preset names (sweep axes, tuning splits)."""
    from hexajax.schema import read_choice, read_list

    names = read_list(table, key, path, default, " of sensor presets", 16)
    names = tuple(read_choice({key: n}, key, path, None, PRESET_NAMES) for n in names)
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}{key}: repeated presets in {list(names)}")
    return names


def parse_presets(table, key, where, spec=None) -> tuple[str, ...]:
    """A declared field's list of distinct preset names (hexajax.fields ``parse``)."""
    return read_presets(table, key, where, None)


def harsher(name: str) -> tuple[str, ...]:
    """``name`` and every preset after it in PRESET_NAMES (what a held-out test adds)."""
    return PRESET_NAMES[PRESET_NAMES.index(name) :]


def with_values(sensors, values: dict):
    """(Member-stacked) ``sensors`` with the fields of ``values`` {field: value}, the same for
    every member (traceable); None stays None (no member flies a sensor model)."""
    if sensors is None or not values:
        return sensors
    from hexajax import tunable

    shape = jnp.shape(sensors.truth)
    for field, value in values.items():
        sensors = tunable.replace(sensors, field, jnp.broadcast_to(value, shape))
    return sensors


def stack_presets(names) -> Sensors:
    """Sensors whose leaves are (n,) arrays: member i flies preset ``names[i]``."""
    table = {n: Sensors.preset(n) for n in set(names)}
    return stack([table[n] for n in names])


@pytree_dataclass
class SensorCoefficients:
    """Per-rollout constants of the gyro filter (``prepare``)."""

    b0: Leaf
    b1: Leaf
    b2: Leaf
    a1: Leaf
    a2: Leaf
    on: Scalar  # cutoff > 0


def prepare(s: Sensors, dt) -> SensorCoefficients:
    """Gyro low-pass coefficients: direct form II biquad, or the first-order filter written in
    the same form (b0 = α, a1 = α − 1, others 0)."""
    # Off (cutoff 0): coefficients of a harmless filter at a quarter of the rate, never used
    # (a near-zero cutoff would round 1 + a1 + a2 to 0 in float32 and put NaN in the carry).
    on = s.gyro_cutoff_hz > 0
    cutoff = jnp.where(
        on, jnp.clip(jnp.asarray(s.gyro_cutoff_hz), 1e-3, NYQUIST_FRACTION / dt), 0.25 / dt
    )
    if s.gyro_filter == "first_order":
        alpha = 1.0 - jnp.exp(-2.0 * math.pi * cutoff * dt)
        zero = jnp.zeros_like(alpha)
        return SensorCoefficients(alpha, zero, zero, alpha - 1.0, zero, on)
    return SensorCoefficients(*filters.butterworth(cutoff, dt), on)


def _filter(k: SensorCoefficients, state, x):
    """One step of the direct form II filter; state (d1, d2). Returns (state, output)."""
    return filters.biquad_step((k.b0, k.b1, k.b2, k.a1, k.a2), state, x)


def _filter_at_rest(k: SensorCoefficients, x):
    """Filter state whose output is x forever for the constant input x (unit DC gain)."""
    return filters.biquad_at_rest((k.b0, k.b1, k.b2, k.a1, k.a2), x)


@pytree_dataclass
class SensorState:
    """What the sensors and the onboard estimator carry from step to step."""

    gyro_bias: tuple  # true gyro bias (3) [rad/s]
    accel_bias: tuple  # (3) [m/s²]
    baro_bias: Leaf  # [m]
    specific_force: tuple  # true specific force over the last step, body frame (3) [m/s²]
    aiding: tuple  # GNSS-derived inertial acceleration (3) [m/s²]
    quaternion: tuple  # estimated attitude (4)
    bias_estimate: tuple  # Mahony integral term (3) [rad/s]
    altitude: Leaf  # estimated [m]
    climb_rate: Leaf  # estimated [m/s]
    gyro_filter: tuple  # (3) filter states (d1, d2)
    # (roll, pitch) of the aligned estimate minus the truth at t = 0 [rad]: the tilt the
    # accelerometer's turn-on bias puts on the estimate, constant through a flight (0 when the
    # controllers read the truth). The flight metrics judge attitude against it (metrics.py).
    alignment: tuple
    # The last max_delay readings and rotor commands, newest first, each step's packed into one
    # row: (max_delay, 12) and (max_delay, n) arrays (two loop-carried values instead of ~70).
    measurements: Leaf
    commands: Leaf


def _rest_force(quaternion, gravity):
    rows = vec.quat_rotation(quaternion)
    return vec.matTvec(rows, (0.0, 0.0, gravity))


def _aligned(quaternion, rest, read):
    """The attitude whose expected specific force points along ``read`` (the body-frame reading
    at rest) instead of ``rest`` (the true one): ``quaternion`` ⊗ d, d the shortest rotation from
    the read direction to the true one, d ∝ (1 + a·b, a × b) for unit a = read, b = rest (no
    trigonometry). Mahony's correction is zero there, so ground alignment ends at it."""
    a, b = _unit(read), _unit(rest)
    turn = vec.quat_derivative(quaternion, vec.cross(a, b))  # ½ q ⊗ (0, a × b)
    q = vec.add(vec.scale(1.0 + vec.dot(a, b), quaternion), vec.scale(2.0, turn))
    return vec.scale(1.0 / jnp.sqrt(vec.dot(q, q)), q)


def _trimmed(quaternion, accel_bias, gravity):
    """The true attitude at which the aligned estimate reads ``quaternion``: the body-frame
    gravity direction u' with g u' + b_a ∥ u (u that of ``quaternion``), reached by the shortest
    rotation from u. ``_aligned`` of it gives ``quaternion`` back exactly."""
    u = _unit(_rest_force(quaternion, gravity))
    along = vec.dot(u, accel_bias)
    scale = along + jnp.sqrt(along**2 - vec.dot(accel_bias, accel_bias) + gravity**2)
    down = vec.scale(1.0 / gravity, vec.sub(vec.scale(scale, u), accel_bias))
    return _aligned(quaternion, u, down)


def init_state(s: Sensors, k: SensorCoefficients, body, key, gravity):
    """(the sensor state at t = 0, the body as it then flies). Turn-on biases are drawn from
    ``key``. The estimator is initialised as an autopilot's ground alignment leaves it: at the
    true heading, altitude and climb rate, the gyro's turn-on bias calibrated out, and the tilt
    the biased accelerometer reads (its error b_a / g is there from the start: the estimator's
    fixed point, ``_aligned``). The body starts trimmed for that estimate (``_trimmed``): the
    estimate reads the scenario's attitude, and the truth is off by the tilt error, as in a
    steady hover after take-off (a vehicle that took off level would level its estimate, not
    itself). The latency buffers are full of the first reading (the estimate) and the first
    commands."""
    dtype = body.position[2].dtype
    draw = jax.random.normal(key, (6,), dtype)
    gyro_bias = tuple(s.gyro_bias * draw[i] for i in range(3))
    accel_bias = tuple(s.accel_bias * draw[3 + i] for i in range(3))
    reads_truth = s.truth > 0.5  # the controllers read the true state: nothing to trim for
    trimmed = _trimmed(body.quaternion, accel_bias, gravity)
    body = dataclasses.replace(
        body,
        quaternion=tuple(jnp.where(reads_truth, q, t) for q, t in zip(body.quaternion, trimmed)),
    )
    rest = _rest_force(body.quaternion, gravity)
    aligned = _aligned(body.quaternion, rest, vec.add(rest, accel_bias))
    truth = measure(body)
    estimate = measure_from(aligned, body.body_rates, body.position[2], body.velocity[2])
    first = jax.tree.map(lambda t, e: jnp.where(reads_truth, t, e), truth, estimate)
    read, true = euler_components(aligned), euler_components(body.quaternion)
    alignment = tuple(jnp.where(reads_truth, 0.0, read[i] - true[i]) for i in range(2))
    state = SensorState(
        gyro_bias=gyro_bias,
        accel_bias=accel_bias,
        baro_bias=jnp.zeros((), dtype),
        specific_force=rest,
        aiding=(jnp.zeros((), dtype),) * 3,
        quaternion=aligned,
        bias_estimate=gyro_bias,
        altitude=body.position[2],
        climb_rate=body.velocity[2],
        gyro_filter=tuple(_filter_at_rest(k, w) for w in body.body_rates),
        alignment=alignment,
        measurements=jnp.tile(_pack(first), (s.max_delay, 1)),
        commands=jnp.tile(_pack(body.rotor_speed), (s.max_delay, 1)),
    )
    return state, body


def _pack(tree) -> jnp.ndarray:
    return jnp.stack(jax.tree.leaves(tree))


def _delayed(buffer, current, delay, max_delay: int):
    """The entry ``delay`` steps old of [current] + buffer (a pytree like ``current``), exactly
    (an index, no arithmetic), and the buffer shifted by one step."""
    k = jnp.clip(jnp.round(delay), 0, max_delay)
    history = jnp.concatenate([_pack(current)[None], buffer])
    row = history[0]
    for j in range(1, max_delay + 1):  # selects, not a gather: elementwise under vmap
        row = jnp.where(k == j, history[j], row)
    leaves, tree = jax.tree.flatten(current)
    out = jax.tree.unflatten(tree, [row[i] for i in range(len(leaves))])
    return out, history[:max_delay]


def _unit(v):
    return vec.scale(1.0 / jnp.sqrt(vec.dot(v, v) + 1e-12), v)


def vibration_scale(rotor_speed: tuple, hover_speed):
    """mean_i Ω_i² / Ω_hover²: vibration from rotor imbalance grows with the imbalance force."""
    return sum(w * w for w in rotor_speed) / (len(rotor_speed) * hover_speed**2)


def sense(
    s: Sensors,
    k: SensorCoefficients,
    st: SensorState,
    body,
    truth: Measurement,
    noise,
    dt,
    gravity,
    hover_speed,
):
    """One control period of sensing and estimation. ``body`` is the true state before the step,
    ``truth`` its exact Measurement, ``noise`` N_SENSOR_NOISE standard normals of the step then
    N_WALK_NOISE random-walk increments (per √step: nonzero at a block's first step only,
    ``hexajax.step.ClosedLoop.block``).

    Returns (state, what the controllers read (delayed), roll and pitch estimate errors [rad])."""
    rate = 1.0 / dt
    shake = vibration_scale(body.rotor_speed, hover_speed)
    shake2 = shake * shake
    # safe_sqrt: σ = 0 (ideal, or noise switched off) must not give an infinite derivative.
    gyro_sigma = safe_sqrt(s.gyro_noise**2 * rate + s.gyro_vibration**2 * shake2)
    accel_sigma = safe_sqrt(s.accel_noise**2 * rate + s.accel_vibration**2 * shake2)
    walk = jnp.sqrt(dt)
    gyro_bias = tuple(b + s.gyro_walk * walk * noise[7 + i] for i, b in enumerate(st.gyro_bias))
    gyro = tuple(
        w + b + gyro_sigma * noise[i] for i, (w, b) in enumerate(zip(body.body_rates, gyro_bias))
    )
    accel = tuple(
        f + b + accel_sigma * noise[3 + i]
        for i, (f, b) in enumerate(zip(st.specific_force, st.accel_bias))
    )
    baro_bias = st.baro_bias + s.baro_walk * walk * noise[10]
    baro = body.position[2] + baro_bias + s.baro_noise * noise[6]
    # Each reading feeds several outputs: computed once (hexajax.fusion).
    gyro, accel = share((gyro, accel))

    # Mahony: e = â × v̂, v̂ the body-frame direction of the expected specific force.
    rows = share(vec.quat_rotation(st.quaternion))
    up = rows[2]
    expected = vec.matTvec(rows, vec.add(st.aiding, (0.0, 0.0, gravity)))
    e = share(vec.cross(_unit(accel), _unit(expected)))
    bias_estimate = tuple(b - s.attitude_ki * ei * dt for b, ei in zip(st.bias_estimate, e))
    omega = tuple(g - b + s.attitude_kp * ei for g, b, ei in zip(gyro, bias_estimate, e))
    q = vec.add(st.quaternion, vec.scale(dt, vec.quat_derivative(st.quaternion, omega)))
    q = share(vec.scale(1.0 / jnp.sqrt(vec.dot(q, q)), q))

    # Altitude: complementary filter of the baro and the vertical specific force.
    wh = s.altitude_bandwidth
    error = baro - st.altitude
    climb_accel = vec.dot(up, accel) - gravity
    climb = st.climb_rate + dt * (climb_accel + wh * wh * error)
    altitude = st.altitude + dt * (st.climb_rate + 2.0 * wh * error)

    filtered = [_filter(k, f, g) for f, g in zip(st.gyro_filter, gyro)]
    filter_state = tuple(f for f, _ in filtered)
    rates = tuple(jnp.where(k.on, y, g) for (_, y), g in zip(filtered, gyro))
    rates = share(vec.sub(rates, bias_estimate))
    estimate = measure_from(q, rates, altitude, climb)
    read = jax.tree.map(lambda t, m: jnp.where(s.truth > 0.5, t, m), truth, estimate)
    read, buffer = _delayed(st.measurements, read, s.measurement_delay, s.max_delay)
    read = share(read)  # what every controller output depends on: computed once
    errors = tuple(
        jnp.where(s.truth > 0.5, 0.0, estimate.euler[i] - truth.euler[i]) for i in range(2)
    )
    new = dataclasses.replace(
        st,
        gyro_bias=gyro_bias,
        baro_bias=baro_bias,
        quaternion=q,
        bias_estimate=bias_estimate,
        altitude=altitude,
        climb_rate=climb,
        gyro_filter=filter_state,
        measurements=buffer,
    )
    return new, read, errors


def actuate(s: Sensors, st: SensorState, rotor_cmd: tuple):
    """(state, the rotor commands the motors get now: those of actuator_delay steps ago)."""
    out, buffer = _delayed(st.commands, tuple(rotor_cmd), s.actuator_delay, s.max_delay)
    return dataclasses.replace(st, commands=buffer), out


def observe_motion(s: Sensors, st: SensorState, old, new, dt, gravity) -> SensorState:
    """Keep the true specific force of the step just integrated (old → new body), in the new
    body frame (what the accelerometer reads at the next step), and update the GNSS-derived
    acceleration."""
    accel = vec.scale(1.0 / dt, vec.sub(new.velocity, old.velocity))
    force = vec.matTvec(vec.quat_rotation(new.quaternion), vec.add(accel, (0.0, 0.0, gravity)))
    beta = 1.0 - jnp.exp(-s.aiding_bandwidth * dt)
    aiding = tuple(a + beta * (x - a) for a, x in zip(st.aiding, accel))
    return dataclasses.replace(st, specific_force=force, aiding=aiding)
