"""Attitude controllers (the paper's TDC SCAS and its PID baseline) with shared heave/yaw loops."""

from hexajax.control.loop import control_step, init_memory
from hexajax.control.outer import OuterGains
from hexajax.control.pid import PID, PIDGains
from hexajax.control.protocol import AttitudeController, NoCoefficients
from hexajax.control.tdc import TDC, TDCGains

# The controllers a config, a gains file or a sweep names (indi: the INDI form of the TDC).
KINDS = ("tdc", "indi", "pid")


def make(kind: str, gains=None, vehicle=None):
    """The controller of ``kind`` with ``gains`` (default: the paper's for ``vehicle``)."""
    if kind == "pid":
        return PID(gains or PIDGains.paper(vehicle))
    if kind == "indi":
        return TDC.indi(gains, vehicle)
    if kind == "tdc":
        return TDC(gains or TDCGains.paper(vehicle))
    raise ValueError(f"controller: unknown {kind!r}; allowed: {', '.join(KINDS)}")


__all__ = ["KINDS", "AttitudeController", "NoCoefficients", "OuterGains", "PID", "PIDGains",
           "TDC", "TDCGains", "control_step", "init_memory", "make"]  # fmt: skip
