"""``hexajax acai``: the available control authority index of a rotor health state, and the
thrust-to-weight ratio hover needs with it (hexajax/analysis.py)."""

from __future__ import annotations

import math

from hexajax.cli import common
from hexajax.errors import ConfigError

OVERRIDES = ("mass", "arm_length", "max_rotor_thrust", "moment_ratio")


def add_arguments(p) -> None:
    p.add_argument("--config", help="TOML file with a [vehicle] table (default: the Firefly)")
    p.add_argument("--layout", choices=("PNPNPN", "PPNNPN"), help="override the vehicle's")
    p.add_argument("--mass", type=float, help="[kg] (default: the vehicle's, 1.53)")
    p.add_argument("--arm-length", type=float, help="[m] (default: the vehicle's, 0.215)")
    p.add_argument("--max-rotor-thrust", type=float, help="[N] (default b Ω_max² = 7.505 N)")
    p.add_argument("--moment-ratio", type=float, help="d/b [m] (default 0.016)")
    p.add_argument("--health", help="η per rotor, e.g. 1,1,0,1,1,1 (default: all 1)")
    p.add_argument("--no-yaw", action="store_true", help="give up yaw (3-axis index)")
    p.add_argument("--json", action="store_true", help="print JSON")


def health(text: str | None, n: int) -> list[float]:
    """η per rotor of ``--health`` (default all 1)."""
    text = text or ",".join(["1"] * n)
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise ConfigError(f"--health: expected {n} comma-separated numbers, got {text!r}") from None
    if len(values) != n or not all(0.0 <= h <= 1.0 for h in values):
        raise ConfigError(f"--health: need {n} values in [0, 1] (one per rotor), got {text!r}")
    return values


def run(args) -> int:
    import json

    from hexajax.analysis import acai_arguments, hover_acai, min_thrust_to_weight

    vehicle = common.config_vehicle(args)
    if args.layout:
        from hexajax.layout import layout

        angles, signs = layout(args.layout)
        vehicle = vehicle.replace(arm_angles=angles, spin_signs=signs)
    eta = health(args.health, vehicle.n_rotors)
    overrides = {}
    for name in OVERRIDES:
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and 0 < value <= 1e6):
            raise ConfigError(
                f"--{name.replace('_', '-')}: must be > 0 and <= 1e6 (finite), got {value!r}"
            )
        if value is not None:
            overrides[name] = value
    kwargs = acai_arguments(vehicle) | overrides
    yaw = not args.no_yaw
    index = float(hover_acai(health=eta, yaw=yaw, **kwargs))
    kwargs.pop("max_rotor_thrust")
    tw = min_thrust_to_weight(health=eta, yaw=yaw, **kwargs)
    result = {
        "layout": args.layout or "config",
        "health": eta,
        "yaw": yaw,
        "acai": index if math.isfinite(index) else None,
        "controllable": bool(index > 1e-9),
        "min_thrust_to_weight_for_hover": None if math.isinf(tw) else tw,
    }
    if args.json:
        print(json.dumps(result, allow_nan=False))
    else:
        axes = "T, L, M, N" if yaw else "T, L, M (yaw given up)"
        need = "none (never controllable)" if math.isinf(tw) else f"{tw:.3f}"
        verdict = "controllable" if result["controllable"] else "NOT controllable"
        print(f"ACAI ({axes}) = {index:.4f} -> {verdict}")
        print(f"minimum thrust-to-weight for hover with this health: {need}")
    return 0
