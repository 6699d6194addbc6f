"""Robustness sweeps: every fault case × wind × vehicle perturbation × controller, streamed.

from hexajax.sweep import config, sweep
info = sweep(config.build(preset="quick"), "runs/sweep-quick")
"""

from __future__ import annotations

import resource
from pathlib import Path

from hexajax.sweep import config, plan, results, runner


def sweep(
    cfg, out, resume: bool = False, force: bool = False, progress: bool = True, vehicle=None
) -> dict:
    """Run (or continue) a sweep into ``out`` and write its tables, figures and report
    (process 0 only, when several processes share the sweep; the others return {})."""
    frame = runner.run(cfg, out, resume=resume, force=force, progress=progress, vehicle=vehicle)
    if frame is None:
        return {}
    wall = runner.read_manifest(Path(out)).get("wall_s", 0.0)  # all calls, resumed ones too
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return results.write(Path(out), cfg, frame, wall, peak_mb)


__all__ = ["config", "plan", "results", "runner", "sweep"]
