"""``scan``: ``jax.lax.scan`` of a step, flown by the fused kernel where the backend says so.

The kernel is generated from the jaxpr of the very step given (``codegen``), called through
``jax.ffi`` once per K steps (a noise block), batched over every vmapped member at once
(``vmap_method="broadcast_all"``: the kernel loops over members itself). Derivatives
(``jvp``, and reverse mode through it) are those of the XLA scan of the same jaxpr
(``custom_jvp``): a differentiated flight runs on XLA, an evaluated one on the kernel.

Backends: ``"xla"`` (the reference, and the only one off the CPU), ``"kernel"``. Set with
``set_backend`` or ``HEXAJAX_BACKEND``; the CLI's ``--backend``. A step the generator cannot
translate, or a machine without a C++ compiler, flies on XLA with one notice naming why.
"""

from __future__ import annotations

import os
import warnings

import jax
import numpy as np
from jax.extend import core as jcore

from hexajax.errors import ConfigError
from hexajax.kernel.build import BuildError, load
from hexajax.kernel.codegen import Unsupported
from hexajax.kernel.source import kernel_source

BACKENDS = ("xla", "kernel")
BACKEND_ENV = "HEXAJAX_BACKEND"
_backend: str | None = None
_noticed: set[str] = set()
_built: dict = {}


def set_backend(name: str) -> None:
    if name not in BACKENDS:
        raise ConfigError(f"backend: {name!r} is not one of {', '.join(BACKENDS)}")
    global _backend
    if name != _backend:
        jax.clear_caches()  # compiled flights of the other backend are cached by jit
    _backend = name


def backend() -> str:
    """The backend in force: ``set_backend``'s, else ``HEXAJAX_BACKEND``'s, else ``xla``."""
    name = _backend or os.environ.get(BACKEND_ENV, "").strip() or "xla"
    if name not in BACKENDS:
        raise ConfigError(f"{BACKEND_ENV}: {name!r} is not one of {', '.join(BACKENDS)}")
    if name == "kernel" and jax.default_backend() != "cpu":
        return "xla"
    return name


def _notice(message: str) -> None:
    if message not in _noticed:
        _noticed.add(message)
        warnings.warn(f"fused kernel: {message}; flying on XLA", stacklevel=3)


def scan(step, carry, xs, length=None):
    """``jax.lax.scan(step, carry, xs)`` (same contract), on the backend in force."""
    if backend() == "xla":
        return jax.lax.scan(step, carry, xs, length=length)
    flat_xs, xs_tree = jax.tree.flatten(xs)
    if length is None:
        length = flat_xs[0].shape[0]
    x0 = jax.tree.unflatten(xs_tree, [x[0] for x in flat_xs])
    closed, out_shape = jax.make_jaxpr(step, return_shape=True)(carry, x0)
    flat_carry, carry_tree = jax.tree.flatten(carry)
    y_tree = jax.tree.structure(out_shape[1])
    try:
        kernel = _kernel(closed, len(flat_carry))
    except (Unsupported, BuildError) as err:
        _notice(str(err))
        return jax.lax.scan(step, carry, xs, length=length)
    new_carry, ys = _fused(kernel, closed, len(flat_carry), length)(
        list(closed.consts), flat_carry, flat_xs
    )
    return jax.tree.unflatten(carry_tree, new_carry), jax.tree.unflatten(y_tree, ys)


def _kernel(closed, n_carry):
    key = (str(closed.jaxpr), n_carry)
    if key not in _built:
        _built[key] = load(kernel_source(closed, n_carry))
    return _built[key]


def _fused(target, closed, n_carry, length):
    """``fused(consts, carry, xs) -> (carry, ys)``: flat lists in and out."""
    jaxpr = closed.jaxpr
    carry_avals = [v.aval for v in jaxpr.invars[:n_carry]]
    y_avals = [v.aval for v in jaxpr.outvars[n_carry:]]
    results = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in carry_avals] + [
        jax.ShapeDtypeStruct((length, *a.shape), a.dtype) for a in y_avals
    ]

    def xla(consts, c, x):
        def body(c, x):
            outs = jcore.jaxpr_as_fun(jcore.ClosedJaxpr(jaxpr, consts))(*c, *x)
            return outs[:n_carry], outs[n_carry:]

        return jax.lax.scan(body, c, x, length=length)

    @jax.custom_jvp
    def fused(consts, c, x):
        call = jax.ffi.ffi_call(target, tuple(results), vmap_method="broadcast_all")
        outs = call(*consts, *c, *x, threads=np.int64(_threads()), steps=np.int64(length))
        return list(outs[:n_carry]), list(outs[n_carry:])

    fused.defjvp(lambda primals, tangents: jax.jvp(xla, primals, tangents))
    return fused


def _threads() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
