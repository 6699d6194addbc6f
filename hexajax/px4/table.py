"""The ``[px4]`` table of a simulate or tune config: where the px4 controller's parameters come
from, then single parameters on top.

    [px4]
    params = "my_hexa.params"     # a QGroundControl .params file or an airframe script, or
    airframe = "typhoon_h480"     # a built-in airframe (PX4's 6011_gazebo-classic_typhoon_h480)
    MC_ROLLRATE_P = 0.1           # any modelled parameter, by its PX4 name (or in lower case)

Without ``params`` or ``airframe`` the controller flies PX4's defaults on the vehicle's own rotor
geometry; a file that sets CA_ROTOR_COUNT brings its geometry too.
"""

from __future__ import annotations

import dataclasses

from hexajax import tunable
from hexajax.errors import ConfigError
from hexajax.px4 import params
from hexajax.px4.controller import PX4
from hexajax.px4.gains import PX4Gains
from hexajax.schema import read_choice, read_gain

AIRFRAMES = ("typhoon_h480",)


def read(t: dict, path: str = "px4.") -> PX4:
    names = params.gain_names()
    unknown = [k for k in t if k not in ("params", "airframe") and k.upper() not in names]
    if unknown:
        raise ConfigError(
            f"{path}{unknown[0]}: not a PX4 parameter hexajax models; allowed: "
            f"params, airframe, {', '.join(names)}"
        )
    if "params" in t and "airframe" in t:
        raise ConfigError(f"{path}params: give either params or airframe")
    if "params" in t:
        if not isinstance(t["params"], str):
            raise ConfigError(f"{path}params: expected a file name, got {t['params']!r}")
        base = params.read(t["params"], f"{path}params")
    elif "airframe" in t:
        from hexajax.px4.typhoon import px4_controller

        read_choice(t, "airframe", path, None, AIRFRAMES)
        base = px4_controller()
    else:
        base = PX4(PX4Gains())
    declared = tunable.declared(base.gains)
    gains = base.gains
    given: dict[str, str] = {}  # gain path -> the key that named it
    for key in t:
        if key in ("params", "airframe"):
            continue
        gain = names[key.upper()]
        if gain in given:
            raise ConfigError(f"{path}{key}: {given[gain]!r} and {key!r} name the same parameter")
        given[gain] = key
        gains = dataclasses.replace(gains, **{gain: read_gain(t, key, path, declared[gain], 1)})
    return dataclasses.replace(base, gains=gains)
