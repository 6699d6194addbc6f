"""Wall time of ``hexajax identify`` on 60 s of a real 1 kHz log, both stages, cold (no
persistent compilation cache): issue 31's target is 60 s on the 2-core machine.

    python experiments/benchmarks/identify_speed.py [FLIGHTLOGS_DIR]

Prints the time of each phase (reading, equation error, output error with its compiles,
validation) and the total, with the CPU.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments" / "benchmarks"))

from timing import cpu_model  # noqa: E402


def main() -> None:
    from hexajax.config import read_vehicle
    from hexajax.identify.run import identify

    logs = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT.parent / "shared" / "flightlogs"
    crazyflie = logs / "crazyflie"
    specs = [(str(crazyflie / "log10"), (35.0, 65.0)), (str(crazyflie / "log15"), (55.0, 85.0))]
    vehicle = read_vehicle(tomllib.loads((ROOT / "examples" / "crazyflie.toml").read_text()))
    start = last = time.perf_counter()
    phases = []

    def progress(message: str) -> None:
        nonlocal last
        now = time.perf_counter()
        if phases:
            phases[-1][1] = now - last
        if not message.startswith("output error: Adam step") and "Gauss-Newton step" not in message:
            phases.append([message, 0.0])
            last = now

    result = identify(specs, vehicle, progress=progress)
    total = time.perf_counter() - start
    phases[-1][1] = time.perf_counter() - last
    log_s = sum(b - a for _, a, b in result.segments)
    print(f"CPU: {cpu_model()}")
    print(f"log: {log_s:.1f} s airborne at 1 kHz in {len(result.segments)} segments")
    for message, seconds in phases:
        print(f"{seconds:7.1f} s  {message}")
    print(f"{total:7.1f} s  total (target 60 s)")


if __name__ == "__main__":
    main()
