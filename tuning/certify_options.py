"""The options of a certification, declared once (``hexajax.fields``): the members drawn, the
flight, the thresholds of the verdict and the adversary's budget. ``hexajax certify`` reads them
from ``[certify]`` of ``--config`` and from its command line (options derived from these
declarations); docs/config_reference.md lists them. Free of jax: the command line is built from
it before jax loads."""

from __future__ import annotations

import dataclasses

from hexajax.fields import SEED_MAX, declared
from hexajax.modes import MANOEUVRES, Manoeuvre

MAX_MEMBERS = 65536


@dataclasses.dataclass(frozen=True)
class Options:
    members: int = declared(2048, 1, MAX_MEMBERS, doc="envelope draws besides the corners")
    duration: float = declared(6.0, 2.0, 120.0, "s", "flight length")
    dt: float = declared(0.01, 1e-4, 0.05, "s", "control period (PX4's rate loop: 0.0025)")
    manoeuvre: Manoeuvre = declared(
        "steps",
        doc="steps: the tuning manoeuvre's ±5° attitude steps; hold: level attitude, as sweeps fly",
        choices=MANOEUVRES,
    )
    seed: int = declared(0, 0, SEED_MAX, doc="draws and noise keys")
    pass_rate: float = declared(0.95, 0.0, 1.0, doc="share of controllable members that must pass")
    max_crashes: int = declared(0, 0, SEED_MAX, doc="crashes allowed among controllable members")
    rms_deg: float = declared(5.0, 1e-3, 90.0, "deg", "post-fault roll and pitch RMS of a pass")
    adversarial_starts: int = declared(
        64,
        0,
        4096,
        doc="gradient ascents on inertia, mass, gust, turbulence and shear inside the envelope "
        "(tuning/adversary.py; 0: none)",
    )
    adversarial_steps: int = declared(8, 1, 1000, doc="gradient steps per ascent")
