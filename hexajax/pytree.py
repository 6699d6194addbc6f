"""Frozen dataclasses registered as JAX pytrees.

Fields are pytree leaves unless declared with ``static_field()``; static fields select code paths
(and therefore trigger recompilation when changed), leaves are traced values that can be vmapped
or differentiated.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from typing import Any, TypeVar

if sys.version_info >= (3, 11):
    from typing import dataclass_transform
else:  # type checkers read the 3.11 branch; at run time the decorator only has to exist

    def dataclass_transform(**_kwargs):
        return lambda f: f


import jax
import numpy as np

# A pytree field's leaf: a numpy array where built on the host, a jax array (or a tracer) once
# it has been through jit or vmap; a Scalar may also be a Python float until then.
Leaf = jax.Array | np.ndarray
Scalar = jax.Array | np.ndarray | float

T = TypeVar("T")


def static_field(**kwargs: Any) -> Any:
    """A dataclass field stored as pytree metadata (hashable, not traced)."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


# PEP 681: type checkers see the generated __init__ (keyword and positional fields).
@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, static_field))
def pytree_dataclass(cls: type[T]) -> type[T]:
    """Turn ``cls`` into a frozen dataclass that is a JAX pytree."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    return jax.tree_util.register_dataclass(cls)


def replace(obj: T, **changes: Any) -> T:
    """``dataclasses.replace`` re-exported for convenience."""
    return dataclasses.replace(obj, **changes)  # type: ignore[type-var]  # T: any dataclass


def stack(trees: Sequence):
    """Stack pytrees of identical structure along a new leading (member) axis (on the host).

    Members must share their static fields (a scenario's duration and dt, a controller's
    options) and their shapes (e.g. the number of fault entries: pad with ``Faults.none``).
    """
    trees = list(trees)
    if not trees:
        raise ValueError("stack: need at least one member")
    first = jax.tree.structure(trees[0])
    for i, tree in enumerate(trees[1:], start=1):
        if jax.tree.structure(tree) != first:  # type: ignore[operator]  # PyTreeDef has __eq__
            raise ValueError(
                f"stack: member {i} differs from member 0 in its static fields (duration, dt, "
                "controller options) or structure; an ensemble needs them identical"
            )
    try:
        return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *trees)
    except ValueError as e:
        raise ValueError(f"stack: members have different array shapes ({e})") from None
