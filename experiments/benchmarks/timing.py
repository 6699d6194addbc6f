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
