"""Tunes that differ only in their cost's weights or risk measure, one after the other in one
process: how long each takes once the first has compiled (tuning/objective.py, ``Weighting``:
the weights, the overshoot bound and the risk measure are traced, so the rollout's gradient is
compiled once for all of them; the CVaR level alone is static).

The envelope and budgets are notebooks/04_robust_tuning.ipynb's smoke sizes (4 training
members, 2 steps, 4 s flights), where compiling is most of a tune. Prints one JSON line per
tune: its wall and the seconds jax spent tracing and compiling in it.

    python experiments/benchmarks/shared_gradient.py
"""

from __future__ import annotations

import json
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from jax._src import monitoring

from tuning import config as tune_config
from tuning import run

ENVELOPE = {
    "faults": ["F1:3", "F2:2:0.5"],
    "sensors": ["typical", "harsh"],
    "onset_s": [1.0, 1.5],
    "inertia_scale": [0.75, 1.25],
    "turbulence_w20": [0.0, 7.7],
    "train": 4,
    "validation": 2,
    "test": 8,
    "corners": True,
    "train_corners": False,
}
# name: ([objective], [weights]) of each tune, in the order they run
TUNES = {
    "mean": ({"risk": "mean"}, {}),
    "cvar": ({"risk": "cvar"}, {}),
    "blend, altitude weight 3": ({"risk": "blend"}, {"altitude": 3.0}),
    "excess, no overshoot bound": ({"risk": "excess", "max_overshoot_pct": 0.0}, {}),
}


EVENTS = {  # jax's monitoring events: seconds spent tracing, and compiling in XLA
    "trace_s": "/jax/core/compile/jaxpr_trace_duration",
    "compile_s": "/jax/core/compile/backend_compile_duration",
}


def main():
    spent: defaultdict[str, float] = defaultdict(float)
    monitoring.register_event_duration_secs_listener(
        lambda name, secs, **_: spent.__setitem__(name, spent[name] + secs)
    )
    work = Path(tempfile.mkdtemp())
    for k, (name, (objective, weights)) in enumerate(TUNES.items()):
        cfg = tune_config.build(
            {
                "sensors": "typical",
                "envelope": ENVELOPE,
                "objective": dict(alpha=0.25, **objective),
                "weights": weights,
                "flight": {"duration": 4.0},
                "certify_members": 8,
                "optimizer": {"iterations": 2, "eval_every": 1},
            }
        )
        spent.clear()
        start = time.perf_counter()
        run.tune(cfg, work / str(k), progress=False)
        row = dict(tune=name, wall_s=round(time.perf_counter() - start, 1))
        row |= {k: round(spent[event], 1) for k, event in EVENTS.items()}
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
