"""Fused-step backend: the scan body's jaxpr compiled to one C++ loop over members and steps.

``scan`` is ``jax.lax.scan`` on the backend in force (``set_backend``, ``HEXAJAX_BACKEND``).
docs/benchmarks.md has what it measures against XLA.
"""

from hexajax.kernel.fused import BACKENDS, backend, scan, set_backend

__all__ = ["BACKENDS", "backend", "scan", "set_backend"]
