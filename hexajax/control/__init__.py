"""Attitude controllers (the paper's TDC SCAS and its PID baseline, and PX4's attitude and rate
control: hexajax.px4) with shared heave/yaw loops."""

import dataclasses
from typing import TYPE_CHECKING

from hexajax.control.fdi import FDIGains
from hexajax.control.features import FEATURES, Features, parse
from hexajax.control.loop import control_step, init_memory
from hexajax.control.outer import OuterGains
from hexajax.control.pid import PID, PIDGains
from hexajax.control.position import PositionGains
from hexajax.control.protocol import Allocates, AttitudeController, HeaveYaw, NoCoefficients
from hexajax.control.tdc import TDC, TDCGains

if TYPE_CHECKING:
    from hexajax.px4 import PX4

# The controllers a config, a gains file or a sweep names (indi: the INDI form of the TDC; px4:
# PX4's attitude and rate control with its allocation).
KINDS = ("tdc", "indi", "pid", "px4")


def make(spec: str, gains=None, vehicle=None):
    """The controller of ``spec`` = KIND[+FEATURE...] (``hexajax.control.features``: e.g.
    "tdc+fdi") with ``gains`` (default: the paper's for ``vehicle``)."""
    kind, features = parse(spec)
    base: PID | TDC | PX4
    if kind == "pid":
        base = PID(gains or PIDGains.paper(vehicle))
    elif kind == "indi":
        base = TDC.indi(gains, vehicle)
    elif kind == "px4":
        from hexajax import px4  # hexajax.px4 builds on this package

        base = px4.PX4(gains or px4.PX4Gains())
    elif kind == "tdc":
        base = TDC(gains or TDCGains.paper(vehicle))
    else:
        raise ValueError(
            f"controller: unknown {kind!r}; allowed: {', '.join(KINDS)}, each with "
            f"optional +{' +'.join(FEATURES)}"
        )
    return dataclasses.replace(base, features=features)


__all__ = [
    "FEATURES",
    "KINDS",
    "Allocates",
    "AttitudeController",
    "FDIGains",
    "Features",
    "HeaveYaw",
    "NoCoefficients",
    "OuterGains",
    "PID",
    "PIDGains",
    "PositionGains",
    "TDC",
    "TDCGains",
    "control_step",
    "init_memory",
    "make",
    "parse",
]
