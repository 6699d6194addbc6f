"""The one search loop's validation selection (tuning/driver.py), for one point and for a batch
of variants alike; the loop itself is tested through tune and tune --batch (test_tuning.py,
test_batch.py: resume bit for bit, interrupts)."""

import numpy as np

from tuning.driver import select


def test_selection_keeps_a_point_only_where_it_validates_better():
    best, selected = select(2.0, np.zeros(3), 1.5, np.ones(3))
    assert best == 1.5 and isinstance(best, float) and np.all(selected == 1.0)
    best, kept = select(1.5, selected, 1.5, np.full(3, 7.0))  # not better: the old point stays
    assert best == 1.5 and np.all(kept == 1.0)
    best, selected = select(np.inf, np.zeros(3), np.nan, np.ones(3))  # NaN never wins
    assert best == np.inf and np.all(selected == 0.0)


def test_selection_is_per_variant_in_a_batch():
    best, selected = select([3.0, 1.0, 2.0], np.zeros((3, 2)), [2.0, 2.0, 2.0], np.ones((3, 2)))
    assert best == [2.0, 1.0, 2.0]
    np.testing.assert_array_equal(selected, [[1, 1], [0, 0], [0, 0]])
