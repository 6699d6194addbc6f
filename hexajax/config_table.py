"""The inverse of the simulate reader (``hexajax.config.build``): the TOML tables of a
``SimulationConfig``, so that a file written from a flight reads back as that flight.

A certification's worst cases are written through it (tuning/certify.py): the file is made from
the member's own scenario, as certification flew it, so no field can be dropped by a writer that
lists keys by hand. tests/test_schema.py reads every kind of controller back.
"""

from __future__ import annotations

import math

import numpy as np

from hexajax import tunable
from hexajax.config import SimulationConfig, _table_keys, vehicle_table
from hexajax.rotation import quat_to_euler


def _numbers(x) -> float | list[float]:
    a = np.asarray(x, dtype=float)
    return float(a) if a.ndim == 0 else [float(v) for v in a.ravel()]


def controller_tables(controller, px4_source: dict | None = None, carried: bool = False) -> dict:
    """``controller`` and its gain table ([tdc], [pid] or [px4]). ``px4_source``: where a px4
    controller's airframe came from ({"params": file} or {"airframe": name}); a px4 controller
    with its own airframe or thrust model cannot be written without it, unless ``carried``: a
    gains file flown with the config carries them (``hexajax simulate --gains``)."""
    spec = controller.kind + controller.features.suffix
    if controller.kind == "px4":
        from hexajax.px4 import params

        source = dict(px4_source or {})
        own = controller.airframe is not None or controller.thr_mdl_fac != 0.0
        if not source and own and not carried:
            raise ValueError(
                "a px4 controller with its own airframe or THR_MDL_FAC needs px4_source "
                "(the parameter file or airframe it was read from)"
            )
        gains = {
            name: float(getattr(controller.gains, path))
            for name, path in params.gain_names().items()
        }
        return {"controller": spec, "px4": source | gains}
    table = {
        key: _numbers(tunable.get(controller.gains, path))
        for key, path in _table_keys(controller.gains).items()
    }
    if controller.kind == "tdc":
        table |= {
            "accel_filter": bool(controller.accel_filter),
            "delayed_input": controller.delayed_input,
        }
    return {"controller": spec, controller.kind: table}


def sensors_table(sensors) -> str | dict:
    """``sensors``: a preset's name, or the nearest preset with the fields that differ."""
    from hexajax.fields import specs
    from hexajax.modes import GYRO_FILTERS
    from hexajax.sensors import PRESET_NAMES, Sensors

    if sensors is None:
        return "ideal"

    def differences(name):
        preset = Sensors.preset(name)
        out = {}
        for k, spec in specs(Sensors).items():
            v = float(np.asarray(getattr(sensors, k)))
            if v != float(np.asarray(getattr(preset, k))):
                out[k] = round(v) if spec.integer else v  # latencies: whole steps
        if sensors.gyro_filter != preset.gyro_filter:
            assert sensors.gyro_filter in GYRO_FILTERS
            out["gyro_filter"] = sensors.gyro_filter
        return out

    # "ideal" reads only latencies over the true state; the other presets read every field.
    candidates = [n for n in PRESET_NAMES if n != "ideal" or float(sensors.truth) == 1.0]
    name = min(candidates, key=lambda n: len(differences(n)))
    changes = differences(name)
    return {"preset": name, **changes} if changes else name


def scenario_tables(scenario) -> dict:
    """The flight's tables: windows, sensors, [flown], [initial], [commands], [wind] and
    [[faults]] (a fault entry that never fires is left out)."""
    w, f, s = scenario.wind, scenario.faults, scenario.initial
    values = np.asarray(scenario.commands.values, dtype=float)
    inertia = np.asarray(scenario.inertia_scale, dtype=float)
    same = bool(np.all(inertia == inertia[0]))
    faults = []
    for i in range(np.size(f.onset)):
        if not np.isfinite(np.asarray(f.onset)[i]):
            continue
        rate = float(np.asarray(f.rate)[i])
        faults.append(
            {
                "motor": int(np.asarray(f.motor)[i]) + 1,
                "onset": float(np.asarray(f.onset)[i]),
                "alpha": float(np.asarray(f.alpha)[i]),
                "rate": "abrupt" if math.isinf(rate) else rate,
                "offset": float(np.asarray(f.offset)[i]),
                "reversed": bool(np.asarray(f.reversed)[i] > 0.5),
            }
        )
    onset = float(np.asarray(w.gust_onset))
    return {
        "duration": float(scenario.duration),
        "dt": float(scenario.dt),
        "windows": _numbers(scenario.window_edges),
        "sensors": sensors_table(scenario.sensors),
        "flown": {
            "mass_scale": float(np.asarray(scenario.mass_scale)),
            "inertia_scale": float(inertia[0]) if same else _numbers(inertia),
            "thrust_scale": float(np.asarray(scenario.thrust_scale)),
            "motor_lag_scale": float(np.asarray(scenario.motor_lag_scale)),
        },
        "initial": {
            "position": _numbers(s.position),
            "velocity": _numbers(s.velocity),
            "euler_deg": _numbers(np.degrees(np.asarray(quat_to_euler(s.quaternion)))),
            "body_rates": _numbers(s.body_rates),
        },
        "commands": {
            "times": _numbers(scenario.commands.times),
            "altitude": _numbers(values[:, 0]),
            "roll_deg": _numbers(np.degrees(values[:, 1])),
            "pitch_deg": _numbers(np.degrees(values[:, 2])),
            "yaw_deg": _numbers(np.degrees(values[:, 3])),
        },
        "wind": {
            "shear_w20": float(np.asarray(w.shear_w20)),
            "shear_z0_ft": float(np.asarray(w.shear_z0_ft)),
            "direction_deg": float(np.degrees(np.asarray(w.direction))),
            "gust_amplitude": _numbers(w.gust_amplitude),
            "gust_duration": float(np.asarray(w.gust_duration)),
            "turbulence": float(np.asarray(w.turbulence_w20)),
            "airspeed_floor": float(np.asarray(w.airspeed_floor)),
        }
        | ({"gust_onset": onset} if math.isfinite(onset) else {}),  # default: never
        "faults": faults,
    }


def table(sim: SimulationConfig, px4_source: dict | None = None, carried: bool = False) -> dict:
    """The whole config of ``sim``: ``hexajax.config.build`` of it gives ``sim`` back (with the
    gains file, where ``carried``: controller_tables)."""
    out = {
        **controller_tables(sim.controller, px4_source, carried),
        "seed": int(sim.seed),
        "integrator": sim.integrator,
        "decimation": int(sim.decimation),
        **scenario_tables(sim.scenario),
        "vehicle": vehicle_table(sim.vehicle),
    }
    if sim.realisation is not None:
        out["realisation"] = int(sim.realisation)
    return out
