"""How closely two floating-point results must agree in the tests, and why.

- The same compiled function on the same inputs is deterministic on any CPU: such comparisons
  (a resumed run against an uninterrupted one, the same key twice, a copy in a delay buffer)
  stay exact, and say so where they are made.
- Two *different* programs that compute the same numbers (a flight with and without a sensor
  model whose ideal branch hands on the truth, a barrier that only changes fusion) need not
  agree in the last bits: XLA contracts multiply-adds, vectorises and fuses each program on its
  own, differently on each CPU, and a closed loop through a rotor failure carries a last-bit
  difference on. Measured across CPUs on the pinned flights (tests/test_model_terms.py):
  3.6e-15 of a channel's range in the open loop, 7.2e-11 in the closed loop. ``PROGRAM_RTOL``
  is 1e-9 of each array's range: 14× above that, and far below any modelling change.
"""

from __future__ import annotations

import numpy as np

PROGRAM_RTOL = 1e-9


def assert_same_to_roundoff(actual, desired, err_msg: str = "", rtol: float = PROGRAM_RTOL):
    """``actual`` equals ``desired`` to ``rtol`` of the range of its finite entries (NaN and inf
    where they are; booleans and integers exactly)."""
    a, d = np.asarray(actual), np.asarray(desired)
    if a.dtype.kind in "biu" and d.dtype.kind in "biu":
        np.testing.assert_array_equal(a, d, err_msg=err_msg)
        return
    # Non-finite entries (NaN: not flown; inf: never recovered) must be the same ones, exactly.
    np.testing.assert_array_equal(
        np.where(np.isfinite(a), 0.0, a),
        np.where(np.isfinite(d), 0.0, d),
        err_msg=f"{err_msg}: non-finite entries",
    )
    finite = np.isfinite(d)
    scale = float(np.max(np.abs(d[finite]), initial=0.0))
    gap = float(np.max(np.abs(a[finite] - d[finite]), initial=0.0))
    assert gap <= rtol * max(scale, 1e-300), (
        f"{err_msg}: largest difference {gap:.3g} is {gap / max(scale, 1e-300):.3g} of the "
        f"range {scale:.3g}, more than {rtol:g}"
    )
