"""Side-by-side timing of several calls: each compiled first, then alternating rounds."""

from __future__ import annotations

import statistics
import time


def first_and_median(calls: dict, rounds: int) -> tuple[dict, dict]:
    """({name: first-call seconds (the compile)}, {name: median seconds over ``rounds``}), the
    calls alternating within each round so that a noisy machine hits them alike."""
    import jax

    first = {}
    for name, fn in calls.items():
        start = time.perf_counter()
        jax.block_until_ready(fn())
        first[name] = round(time.perf_counter() - start, 2)
    times = {name: [] for name in calls}
    for _ in range(rounds):
        for name, fn in calls.items():
            start = time.perf_counter()
            jax.block_until_ready(fn())
            times[name].append(time.perf_counter() - start)
    return first, {name: statistics.median(t) for name, t in times.items()}


def cpu_model() -> str:
    """The CPU that ran a measurement, as a report should name it: its model name and widest
    vector extension (XLA's code, and so its speed and last bits, differ between them)."""
    import platform

    try:
        text = open("/proc/cpuinfo", encoding="utf-8").read()
    except OSError:  # not Linux
        return platform.processor() or platform.machine()
    name = next(
        (
            line.split(":", 1)[1].strip()
            for line in text.splitlines()
            if line.startswith("model name")
        ),
        platform.machine(),
    )
    flags = next(
        (line.split(":", 1)[1].split() for line in text.splitlines() if line.startswith("flags")),
        [],
    )
    vector = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
    return f"{name} ({vector})"
