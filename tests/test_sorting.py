"""`vpq_jax._geometry._sorting`: each function against the numpy call it replaces
(reference: numpy itself), on random keys with many repeats, sorted keys, a single key
and none."""

from __future__ import annotations

import numpy as np
import pytest

from vpq_jax._geometry._sorting import (
    inverse_permutation,
    stable_order,
    stable_order_rows,
    unique_int_rows,
    unique_ints,
)

# (length, size); 2^40: keys wider than one counting pass (Morton codes)
CASES = [(1000, 7), (5000, 70000), (5000, 2**40), (1, 1), (0, 3)]


def _keys(n: int, size: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, size, n)


@pytest.mark.parametrize(("n", "size"), CASES)
def test_stable_order_is_numpys_stable_argsort(n, size):
    k = _keys(n, size)
    np.testing.assert_array_equal(stable_order(k, size), np.argsort(k, kind="stable"))
    s = np.sort(k)  # already sorted: the identity
    np.testing.assert_array_equal(stable_order(s, size), np.arange(n))


@pytest.mark.parametrize(("n", "size"), CASES)
def test_rows_are_ordered_and_grouped_as_numpy_does(n, size):
    rows = np.stack([_keys(n, size, s) for s in range(3)], axis=1)
    rows[: n // 2, 1] = rows[: n // 2, 0]  # repeats within and across rows
    if n > 10:
        rows[5:10] = rows[0]
    np.testing.assert_array_equal(stable_order_rows(rows, size), np.lexsort(rows.T[::-1]))
    _, inverse = np.unique(rows, axis=0, return_inverse=True)
    np.testing.assert_array_equal(unique_int_rows(rows, size), inverse.reshape(-1))


@pytest.mark.parametrize(("n", "size"), [c for c in CASES if c[1] < 2**20])  # a table of size
def test_unique_ints_is_numpys_unique(n, size):
    a = _keys(n, size).reshape(-1, 1) if n else np.zeros((0, 3), np.int64)
    values, inverse = unique_ints(a, size)
    ref, ref_inverse = np.unique(a, return_inverse=True)
    np.testing.assert_array_equal(values, ref)
    np.testing.assert_array_equal(inverse, ref_inverse.reshape(-1))


def test_keys_outside_the_range_are_refused():
    with pytest.raises(ValueError, match=r"keys must lie in \[0, 5\), got \[0, 5\]"):
        stable_order(np.array([0, 5]), 5)
    with pytest.raises(ValueError, match=r"got \[-1, 2\]"):
        unique_ints(np.array([2, -1]), 5)


def test_inverse_permutation_is_argsort_of_a_permutation():
    order = np.random.default_rng(1).permutation(1000)
    np.testing.assert_array_equal(inverse_permutation(order), np.argsort(order))
