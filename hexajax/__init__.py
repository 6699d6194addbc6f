"""hexajax: differentiable JAX simulator of a fault-tolerant hexacopter (Lee, Choi & Shim, TDC).

The public names load on first use (PEP 562): ``import hexajax`` itself is cheap, so that the
command line can install its signal handlers before jax starts.
"""

import importlib
import os
import sys
from typing import TYPE_CHECKING


def _run_as_the_cli() -> bool:
    """Whether this process is the ``hexajax`` command (console script or ``python -m
    hexajax.cli``), known before anything else loads."""
    argv = getattr(sys, "orig_argv", sys.argv)
    by_module = sys.argv[:1] == ["-m"] and "hexajax.cli" in argv
    return by_module or os.path.basename(sys.argv[0]) == "hexajax"


if _run_as_the_cli():  # a Ctrl-C while numpy and jax load is a request, never a traceback
    from hexajax import interrupt

    interrupt.record_early()

# Eager: ``layout`` is also a submodule's name, and importing the submodule would shadow it.
from hexajax.layout import LAYOUTS, custom_layout, layout  # noqa: F401 (numpy only)

__version__ = "0.1.0"

_EXPORTS = {
    "Allocator": "hexajax.allocation",
    "allocate": "hexajax.allocation",
    "ClosedLoop": "hexajax.step",
    "make": "hexajax.control",
    "PX4": "hexajax.px4.controller",
    "PID": "hexajax.control",
    "TDC": "hexajax.control",
    "OuterGains": "hexajax.control",
    "PIDGains": "hexajax.control",
    "TDCGains": "hexajax.control",
    "State": "hexajax.dynamics",
    "initial_state": "hexajax.dynamics",
    "state_derivative": "hexajax.dynamics",
    "ABRUPT": "hexajax.faults",
    "INCIPIENT_RATE": "hexajax.faults",
    "Faults": "hexajax.faults",
    "fault_gain": "hexajax.faults",
    "LAYOUTS": "hexajax.layout",
    "custom_layout": "hexajax.layout",
    "layout": "hexajax.layout",
    "Metrics": "hexajax.metrics",
    "Trajectory": "hexajax.rollout",
    "member": "hexajax.rollout",
    "simulate": "hexajax.rollout",
    "simulate_ensemble": "hexajax.rollout",
    "simulate_metrics": "hexajax.rollout",
    "simulate_open_loop": "hexajax.rollout",
    "stack": "hexajax.pytree",
    "CommandSchedule": "hexajax.scenario",
    "Scenario": "hexajax.scenario",
    "Sensors": "hexajax.sensors",
    "VehicleParams": "hexajax.vehicle",
    "effectiveness_matrix": "hexajax.vehicle",
    "TURBULENCE_W20": "hexajax.wind",
    "Wind": "hexajax.wind",
}

if TYPE_CHECKING:  # what type checkers and editors see; at run time each loads on first use
    from hexajax.allocation import Allocator, allocate
    from hexajax.control import PID, TDC, OuterGains, PIDGains, TDCGains, make
    from hexajax.dynamics import State, initial_state, state_derivative
    from hexajax.faults import ABRUPT, INCIPIENT_RATE, Faults, fault_gain
    from hexajax.metrics import Metrics
    from hexajax.px4.controller import PX4
    from hexajax.pytree import stack
    from hexajax.rollout import (
        Trajectory,
        member,
        simulate,
        simulate_ensemble,
        simulate_metrics,
        simulate_open_loop,
    )
    from hexajax.scenario import CommandSchedule, Scenario
    from hexajax.sensors import Sensors
    from hexajax.step import ClosedLoop
    from hexajax.vehicle import VehicleParams, effectiveness_matrix
    from hexajax.wind import TURBULENCE_W20, Wind


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    try:  # a submodule, e.g. hexajax.rollout
        return importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError:
        raise AttributeError(f"module 'hexajax' has no attribute {name!r}") from None


def __dir__():
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = [  # explicit, as optax's: tests/test_vehicle.py checks it against _EXPORTS
    "ABRUPT",
    "INCIPIENT_RATE",
    "LAYOUTS",
    "TURBULENCE_W20",
    "Allocator",
    "ClosedLoop",
    "CommandSchedule",
    "Faults",
    "Metrics",
    "OuterGains",
    "PID",
    "PIDGains",
    "PX4",
    "Scenario",
    "Sensors",
    "State",
    "TDC",
    "TDCGains",
    "Trajectory",
    "VehicleParams",
    "Wind",
    "allocate",
    "custom_layout",
    "effectiveness_matrix",
    "fault_gain",
    "initial_state",
    "layout",
    "make",
    "member",
    "simulate",
    "simulate_ensemble",
    "simulate_metrics",
    "simulate_open_loop",
    "stack",
    "state_derivative",
]
