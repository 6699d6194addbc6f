"""hexajax: differentiable JAX simulator of a fault-tolerant hexacopter (Lee, Choi & Shim, TDC)."""

from hexajax.allocation import Allocator, allocate
from hexajax.control import PID, TDC, OuterGains, PIDGains, TDCGains
from hexajax.dynamics import State, initial_state, state_derivative
from hexajax.faults import ABRUPT, INCIPIENT_RATE, Faults, fault_gain
from hexajax.layout import LAYOUTS, custom_layout, layout
from hexajax.metrics import Metrics
from hexajax.rollout import (
    Trajectory,
    member,
    simulate,
    simulate_ensemble,
    simulate_metrics,
    simulate_open_loop,
    stack,
)
from hexajax.scenario import CommandSchedule, Scenario
from hexajax.vehicle import VehicleParams, effectiveness_matrix
from hexajax.wind import TURBULENCE_W20, Wind

__version__ = "0.1.0"

__all__ = [
    "ABRUPT",
    "INCIPIENT_RATE",
    "LAYOUTS",
    "TURBULENCE_W20",
    "Allocator",
    "CommandSchedule",
    "Faults",
    "Metrics",
    "OuterGains",
    "PID",
    "PIDGains",
    "Scenario",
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
    "member",
    "simulate",
    "simulate_ensemble",
    "simulate_metrics",
    "simulate_open_loop",
    "stack",
    "state_derivative",
]
