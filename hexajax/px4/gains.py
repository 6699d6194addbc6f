"""The parameters of PX4's multicopter attitude and rate controllers that hexajax models, each a
tunable gain under its PX4 name (lower case; ``MC_ROLLRATE_P`` is ``mc_rollrate_p``), with
PX4's unit and PX4's own range as its valid range.

Defaults and ranges: PX4-Autopilot's parameter definitions (``mc_att_control_params.yaml``,
``mc_rate_control_params.yaml``, ``imu_gyro_parameters.yaml``), release line v1.15–v1.16, as
listed in docs/px4.md. Where PX4 declares no maximum, the valid range ends at hexajax's
``GAIN_MAX``; tuning ranges are hexajax's choice (``why``), inside PX4's.
"""

from __future__ import annotations

import dataclasses

from hexajax.control.outer import OuterGains
from hexajax.pytree import pytree_dataclass
from hexajax.tunable import GAIN_MAX, check_fields, gain


def _param(default, lo, hi, unit, valid, why):
    return gain(default=default, lo=lo, hi=hi, unit=unit, valid=valid, why=why)


_ANGLE = "rate set point [rad/s] per rad of attitude error"
_RATE_P = "normalised torque per rad/s of rate error"
_RATE_I = "normalised torque per rad of integrated rate error; PX4 declares no maximum"
_RATE_D = "normalised torque per rad/s² of (filtered) angular acceleration"
_RATE_FF = "normalised torque per rad/s of rate set point; PX4 default 0 lies below the range"
_RATE_K = "scales P, I and D (PX4's ideal form; 1 = parallel form)"
_INT_LIM = "bound on the integrator's normalised torque; PX4 declares no maximum"
_RATE_MAX = "bound on the attitude loop's rate set point"
_CUTOFF = (
    "at the control rate; PX4 allows 0 (off) to 1000 Hz; tuned up to the 45 Hz Nyquist "
    "edge of hexajax's default 100 Hz loop"
)


@pytree_dataclass
class PX4Gains:
    """PX4's attitude (MC_*_P, MC_YAW_WEIGHT, MC_*RATE_MAX) and rate (MC_*RATE_P/I/D/FF/K,
    MC_*_INT_LIM, MC_YAW_TQ_CUTOFF) parameters and the gyro filters (IMU_GYRO_CUTOFF,
    IMU_DGYRO_CUTOFF); ``outer``: hexajax's heave loop standing in for PX4's altitude control."""

    mc_roll_p: float = _param(6.5, 1.0, 12.0, "1/s", (0.0, 12.0), _ANGLE)
    mc_pitch_p: float = _param(6.5, 1.0, 12.0, "1/s", (0.0, 12.0), _ANGLE)
    mc_yaw_p: float = _param(2.8, 0.3, 5.0, "1/s", (0.0, 5.0), _ANGLE)
    mc_yaw_weight: float = _param(
        0.4, 0.05, 1.0, "-", (0.0, 1.0), "share of the yaw error the attitude loop acts on"
    )
    mc_rollrate_max: float = _param(220.0, 30.0, 1800.0, "deg/s", (0.0, 1800.0), _RATE_MAX)
    mc_pitchrate_max: float = _param(220.0, 30.0, 1800.0, "deg/s", (0.0, 1800.0), _RATE_MAX)
    mc_yawrate_max: float = _param(200.0, 30.0, 1800.0, "deg/s", (0.0, 1800.0), _RATE_MAX)
    mc_rollrate_p: float = _param(0.15, 0.01, 0.5, "1/(rad/s)", (0.01, 0.5), _RATE_P)
    mc_rollrate_i: float = _param(0.2, 0.01, 2.0, "1/rad", (0.0, GAIN_MAX), _RATE_I)
    mc_rollrate_d: float = _param(0.003, 1e-4, 0.01, "1/(rad/s^2)", (0.0, 0.01), _RATE_D)
    mc_rollrate_ff: float = _param(0.0, 1e-3, 0.5, "1/(rad/s)", (0.0, GAIN_MAX), _RATE_FF)
    mc_rollrate_k: float = _param(1.0, 0.1, 5.0, "-", (0.01, 5.0), _RATE_K)
    mc_rr_int_lim: float = _param(0.3, 0.02, 1.0, "-", (0.0, GAIN_MAX), _INT_LIM)
    mc_pitchrate_p: float = _param(0.15, 0.01, 0.6, "1/(rad/s)", (0.01, 0.6), _RATE_P)
    mc_pitchrate_i: float = _param(0.2, 0.01, 2.0, "1/rad", (0.0, GAIN_MAX), _RATE_I)
    mc_pitchrate_d: float = _param(
        0.003, 1e-4, 0.01, "1/(rad/s^2)", (0.0, GAIN_MAX), _RATE_D + "; PX4 declares no maximum"
    )
    mc_pitchrate_ff: float = _param(0.0, 1e-3, 0.5, "1/(rad/s)", (0.0, GAIN_MAX), _RATE_FF)
    mc_pitchrate_k: float = _param(1.0, 0.1, 5.0, "-", (0.01, 5.0), _RATE_K)
    mc_pr_int_lim: float = _param(0.3, 0.02, 1.0, "-", (0.0, GAIN_MAX), _INT_LIM)
    mc_yawrate_p: float = _param(0.2, 0.02, 0.6, "1/(rad/s)", (0.0, 0.6), _RATE_P)
    mc_yawrate_i: float = _param(0.1, 0.01, 2.0, "1/rad", (0.0, GAIN_MAX), _RATE_I)
    mc_yawrate_d: float = _param(
        0.0,
        1e-4,
        0.01,
        "1/(rad/s^2)",
        (0.0, GAIN_MAX),
        _RATE_D + "; PX4 default 0 lies below the range",
    )
    mc_yawrate_ff: float = _param(0.0, 1e-3, 0.5, "1/(rad/s)", (0.0, GAIN_MAX), _RATE_FF)
    mc_yawrate_k: float = _param(1.0, 0.1, 5.0, "-", (0.01, 5.0), _RATE_K)
    mc_yr_int_lim: float = _param(0.3, 0.02, 1.0, "-", (0.0, GAIN_MAX), _INT_LIM)
    mc_yaw_tq_cutoff: float = _param(
        2.0, 0.5, 10.0, "Hz", (0.0, 10.0), "first-order low-pass of the yaw torque; 0: off"
    )
    imu_gyro_cutoff: float = _param(
        40.0, 5.0, 45.0, "Hz", (0.0, 1000.0), "2nd-order Butterworth of the gyro " + _CUTOFF
    )
    imu_dgyro_cutoff: float = _param(
        20.0, 5.0, 45.0, "Hz", (0.0, 1000.0), "first-order low-pass of the D-term " + _CUTOFF
    )
    outer: OuterGains = dataclasses.field(default_factory=OuterGains)

    def __post_init__(self):
        check_fields(self)


# The gains a PX4 user retunes for an airframe: attitude P and the roll/pitch rate PID.
PX4_FREE = (
    "mc_roll_p",
    "mc_pitch_p",
    "mc_rollrate_p",
    "mc_pitchrate_p",
    "mc_rollrate_i",
    "mc_pitchrate_i",
    "mc_rollrate_d",
    "mc_pitchrate_d",
)
