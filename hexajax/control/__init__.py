"""Attitude controllers (the paper's TDC SCAS and its PID baseline) with shared heave/yaw loops."""

from hexajax.control.loop import control_step, init_memory
from hexajax.control.outer import OuterGains
from hexajax.control.pid import PID, PIDGains
from hexajax.control.protocol import AttitudeController, NoCoefficients
from hexajax.control.tdc import TDC, TDCGains

__all__ = ["AttitudeController", "NoCoefficients", "OuterGains", "PID", "PIDGains", "TDC",
           "TDCGains", "control_step", "init_memory"]  # fmt: skip
