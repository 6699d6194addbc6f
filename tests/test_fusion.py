"""hexajax.fusion.share: exact in value and gradient for every float, and it does make XLA compute
a shared intermediate once (counted in the compiled HLO: a structural check, not a timing)."""

import jax
import jax.numpy as jnp
import numpy as np

from hexajax.fusion import share


def _consumers(x, barrier):
    """Three outputs that all use one intermediate."""
    shared = jnp.sin(x) * 2.0 + x * x
    if barrier:
        shared = share(shared)
    return shared + 1.0, shared * 3.0, jnp.maximum(shared, 0.5)


def test_share_is_exact_for_every_float():
    special = [0.0, -0.0, 1.0, -2.5, 1e-30, 3e38, -3e38, np.inf, -np.inf, np.nan]
    for dtype in (jnp.float32, jnp.float64):
        x = jnp.asarray(special, dtype)
        out = share(x)
        assert out.dtype == x.dtype
        np.testing.assert_array_equal(out, x)
        np.testing.assert_array_equal(jnp.signbit(out), jnp.signbit(x))


def test_share_keeps_values_and_gradients_bit_for_bit():
    x = jnp.linspace(-3.0, 3.0, 1001)
    # Each consumer is one elementwise operation of the shared value (nothing to contract or
    # reorder), so the barrier's program and the plain one agree exactly on any CPU; so do
    # the elementwise gradients.
    for a, b in zip(_consumers(x, False), _consumers(x, True)):
        np.testing.assert_array_equal(a, b)

    def loss(x, barrier):
        return sum(jnp.sum(o) for o in _consumers(x, barrier))

    np.testing.assert_array_equal(jax.grad(loss)(x, False), jax.grad(loss)(x, True))
    tangent = jnp.cos(x)
    # A sum of 3,003 terms, whose order XLA chooses per program: equal to its round-off
    # (3,003 × float64 eps ≈ 7e-13 relative at most).
    np.testing.assert_allclose(
        jax.jvp(lambda x: loss(x, False), (x,), (tangent,))[1],
        jax.jvp(lambda x: loss(x, True), (x,), (tangent,))[1],
        rtol=1e-12,
    )


def test_share_keeps_bool_and_integer_leaves():
    flags, counts = jnp.array([True, False, True]), jnp.array([1, 2, 3])
    out_flags, out_counts = share((flags, counts))
    assert out_flags.dtype == jnp.bool_
    np.testing.assert_array_equal(out_flags, flags)
    np.testing.assert_array_equal(out_counts, counts)


def _sines(barrier):
    x = jnp.linspace(-3.0, 3.0, 1024, dtype=jnp.float32)
    text = jax.jit(lambda x: _consumers(x, barrier)).lower(x).compile().as_text()
    return sum(" sine(" in line for line in text.splitlines())


def test_shared_intermediate_is_compiled_once():
    assert _sines(barrier=False) == 3  # XLA recomputes it in each consumer
    assert _sines(barrier=True) == 1
