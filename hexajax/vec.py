"""Vector algebra on tuples of per-member scalars (structure of arrays).

The rollout keeps every vector component as its own array, so that under ``vmap`` each one is a
contiguous (N,) array and XLA fuses the whole step into vectorised elementwise loops (no small
batched matmuls, stacks or transposes on the hot path).
"""

from __future__ import annotations

from typing import Any

Vec = tuple[Any, ...]


def add(a: Vec, b: Vec) -> Vec:
    return tuple(x + y for x, y in zip(a, b))


def sub(a: Vec, b: Vec) -> Vec:
    return tuple(x - y for x, y in zip(a, b))


def scale(s, a: Vec) -> Vec:
    return tuple(s * x for x in a)


def dot(a: Vec, b: Vec):
    out = a[0] * b[0]
    for x, y in zip(a[1:], b[1:]):
        out = out + x * y
    return out


def cross(a: Vec, b: Vec) -> Vec:
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def quat_rotation(q: Vec) -> tuple[Vec, Vec, Vec]:
    """Rows of the body→inertial rotation matrix of a unit quaternion [w, x, y, z]."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def matvec(rows: tuple[Vec, Vec, Vec], v: Vec) -> Vec:
    return tuple(dot(row, v) for row in rows)


def matTvec(rows: tuple[Vec, Vec, Vec], v: Vec) -> Vec:
    """Transpose(matrix) · v."""
    return tuple(rows[0][j] * v[0] + rows[1][j] * v[1] + rows[2][j] * v[2] for j in range(3))


def quat_derivative(q: Vec, omega: Vec) -> Vec:
    """dq/dt = ½ q ⊗ [0, ω] for body rates ω [rad/s]."""
    w, x, y, z = q
    p, qq, r = omega
    return (
        0.5 * (-x * p - y * qq - z * r),
        0.5 * (w * p + y * r - z * qq),
        0.5 * (w * qq - x * r + z * p),
        0.5 * (w * r + x * qq - y * p),
    )
