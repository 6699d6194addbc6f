"""The values of a translated jaxpr: one C expression per element, and their C types."""

from __future__ import annotations

import math

import numpy as np

LANES = 8  # float32 members per GCC vector (32 bytes: one AVX2 register)


class Unsupported(Exception):
    """The jaxpr uses something the generator does not translate (the message names it)."""


# A value of the jaxpr: its kind ('f' float32, 'i' int32, 'b' bool as an int32 mask of -1/0),
# its shape, and one C expression per element in row-major order.
class Val:
    __slots__ = ("kind", "shape", "elems")

    def __init__(self, kind, shape, elems):
        self.kind, self.shape, self.elems = kind, tuple(shape), list(elems)
        assert len(self.elems) == math.prod(self.shape), (shape, len(self.elems))


def kind_of(dtype) -> str:
    dtype = np.dtype(dtype)
    if dtype == np.float32:
        return "f"
    if dtype == np.int32:
        return "i"
    if dtype == np.bool_:
        return "b"
    raise Unsupported(f"dtype {dtype}")


C_TYPE = {"f": "vf", "i": "vi", "b": "vi"}
MEM_TYPE = {"f": "float", "i": "int32_t", "b": "uint8_t"}


def _float_literal(x) -> str:
    x = float(np.float32(x))
    if math.isnan(x):
        return "bf(NAN)"
    if math.isinf(x):
        return "bf(INFINITY)" if x > 0 else "bf(-INFINITY)"
    return f"bf({x.hex()}f)"


def literal(value, dtype) -> str:
    k = kind_of(dtype)
    if k == "f":
        return _float_literal(value)
    if k == "b":
        return "bi(-1)" if bool(value) else "bi(0)"
    return f"bi({int(value)})"


def constant(array) -> Val:
    array = np.asarray(array)
    return Val(kind_of(array.dtype), array.shape, [literal(v, array.dtype) for v in array.ravel()])


def index_map(shape):
    return np.arange(math.prod(shape), dtype=np.int64).reshape(shape)


def rearranged(v: Val, index, kind=None) -> Val:
    """The value whose elements are v's at the flat positions of ``index`` (an int array)."""
    index = np.asarray(index)
    return Val(kind or v.kind, index.shape, [v.elems[i] for i in index.ravel()])
