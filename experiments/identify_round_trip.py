"""The round trip of docs/identification.md: hexajax flies a hexacopter with known parameters
(I_xx, I_yy × 1.2, motor bandwidth 25 1/s, rotor 3 at α = 0.7) and writes the flight as a CSV
log (IMU noise, 5 ms latency; ``hexajax.identify.synthetic``); ``identify`` recovers it from
the default vehicle as prior. Prints one JSON line: truth, and each parameter's value,
standard error and source.

    python experiments/identify_round_trip.py [--x64] [--seed N]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

REPORTED = (
    "thrust_coeff",
    "inertia_xx",
    "inertia_yy",
    "motor_bandwidth",
    "command_delay",
    "accel_lag",
    "rotor_inertia",
    *(f"health_{i}" for i in range(1, 7)),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--x64", action="store_true", help="float64 (the test's flight)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    import jax

    jax.config.update("jax_enable_x64", args.x64)
    import numpy as np

    from hexajax.identify import synthetic
    from hexajax.identify.run import identify
    from hexajax.vehicle import VehicleParams

    prior = VehicleParams.default()
    truth = prior.replace(inertia=np.asarray(prior.inertia) * 1.2, motor_bandwidth=25.0)
    path = Path(tempfile.mkdtemp()) / "flight.csv"
    flight = synthetic.fly(truth, damaged_rotor=3, alpha=0.7, duration=20.0, seed=args.seed)
    flight.to_csv(path, index=False)
    start = time.perf_counter()
    result = identify([(str(path), None)], prior)
    values = {k: (result.values[k], result.stderr[k], result.source[k]) for k in REPORTED}
    truth_values = {
        "thrust_coeff": float(truth.thrust_coeff),
        "inertia_xx": float(truth.inertia[0]),
        "inertia_yy": float(truth.inertia[1]),
        "motor_bandwidth": 25.0,
        "rotor_inertia": float(truth.rotor_inertia),
        "health_3": 0.7,
    }
    print(
        json.dumps(
            dict(
                x64=args.x64,
                seed=args.seed,
                wall_s=round(time.perf_counter() - start, 1),
                truth=truth_values,
                identified=values,
            )
        )
    )


if __name__ == "__main__":
    main()
