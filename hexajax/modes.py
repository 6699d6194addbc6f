"""The named modes of a flight, a controller and a tune, as ``Literal`` types (what the type
checker holds a field to) with the tuple of their names (what a reader allows, in the order its
message lists them). Free of numpy and jax: the command line's choices come from here."""

from __future__ import annotations

from typing import Literal, get_args

__all__ = [
    "ALLOCATORS",
    "GYRO_FILTERS",
    "INTEGRATORS",
    "MANOEUVRES",
    "METHODS",
    "AllocatorName",
    "GyroFilter",
    "Integrator",
    "Manoeuvre",
    "Method",
]

Manoeuvre = Literal["hold", "steps"]  # level attitude; the ±5° attitude steps of tuning
Integrator = Literal["rk4", "euler"]
AllocatorName = Literal["clip", "wls"]  # yaw-first clipping; constrained (hexajax.allocation)
GyroFilter = Literal["biquad", "first_order"]
Method = Literal["adam", "cmaes", "random"]  # tuning/search.py

MANOEUVRES: tuple[Manoeuvre, ...] = get_args(Manoeuvre)
INTEGRATORS: tuple[Integrator, ...] = get_args(Integrator)
ALLOCATORS: tuple[AllocatorName, ...] = get_args(AllocatorName)
GYRO_FILTERS: tuple[GyroFilter, ...] = get_args(GyroFilter)
METHODS: tuple[Method, ...] = get_args(Method)
