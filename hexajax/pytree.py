"""Frozen dataclasses registered as JAX pytrees.

Fields are pytree leaves unless declared with ``static_field()``; static fields select code paths
(and therefore trigger recompilation when changed), leaves are traced values that can be vmapped
or differentiated.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax

T = TypeVar("T")


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Turn ``cls`` into a frozen dataclass that is a JAX pytree."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    return jax.tree_util.register_dataclass(cls)


def static_field(**kwargs: Any) -> Any:
    """A dataclass field stored as pytree metadata (hashable, not traced)."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


def replace(obj: T, **changes: Any) -> T:
    """``dataclasses.replace`` re-exported for convenience."""
    return dataclasses.replace(obj, **changes)
