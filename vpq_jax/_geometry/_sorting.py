"""Sorting and grouping of index arrays (vertex and face indices) in linear time, and of
rows of numbers (`unique_rows`).

A mesh's index arrays hold small non-negative integers: a counting sort orders them in
O(n + size), where numpy's stable sort of int64 is a timsort. Each function here returns
exactly what the numpy call it replaces returns (its docstring names it; tests compare
them): on the 15.7 M corners of a 5.24 M-face icosphere, ``np.argsort(kind="stable")``
took 2.9 s and `stable_order` 0.55 s (0.24 s for the corners in mesh order, which are
nearly sorted); ``np.unique(return_inverse=True)`` 2.9 s and `unique_ints` 0.37 s.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int


def _check(keys: np.ndarray, size: int) -> np.ndarray:
    keys = np.ascontiguousarray(keys).reshape(-1)
    if len(keys) and (keys.min() < 0 or keys.max() >= size):
        raise ValueError(f"keys must lie in [0, {size}), got [{keys.min()}, {keys.max()}]")
    return keys


# Keys of at most this many values (or twice as many as there are keys) are counted in
# one pass; wider keys (Morton codes) go by `DIGIT_BITS` at a time, least significant
# first, each pass stable.
ONE_PASS = 2**22
DIGIT_BITS = 16


def stable_order(keys: Int[np.ndarray, " n"], size: int) -> Int[np.ndarray, " n"]:
    """``np.argsort(keys, kind="stable")`` for integer ``keys`` in [0, ``size``), by
    counting sorts (`_sorting_numba.counting_order`)."""
    from ._sorting_numba import counting_order

    keys, size = _check(keys, size), int(size)
    if size <= max(ONE_PASS, 2 * len(keys)):
        return counting_order(keys, size)
    order = np.arange(len(keys))
    mask = (1 << DIGIT_BITS) - 1
    for shift in range(0, (size - 1).bit_length(), DIGIT_BITS):
        order = order[counting_order((keys[order] >> shift) & mask, mask + 1)]
    return order


def stable_order_rows(keys: Int[np.ndarray, "n k"], size: int) -> Int[np.ndarray, " n"]:
    """``np.lexsort(keys.T[::-1])``: the stable order of the rows of ``keys`` (integers in
    [0, ``size``)) by their first column, then the second, ..., by counting sorts from
    the last column (least significant) to the first."""
    keys = np.asarray(keys)
    order = np.arange(len(keys))
    for j in range(keys.shape[1] - 1, -1, -1):
        order = order[stable_order(keys[order, j], size)]
    return order


def unique_ints(
    a: Int[np.ndarray, "..."], size: int
) -> tuple[Int[np.ndarray, " m"], Int[np.ndarray, " n"]]:
    """``np.unique(a, return_inverse=True)`` (flattened) for integers in [0, ``size``):
    the values present in increasing order and each entry's index among them, from a
    table of which values are present (no sort; ``size`` bytes: for index arrays)."""
    a = _check(a, size)
    present = np.zeros(int(size), bool)
    present[a] = True
    rank = np.cumsum(present) - 1
    return np.flatnonzero(present), rank[a]


def unique_int_rows(keys: Int[np.ndarray, "n k"], size: int) -> Int[np.ndarray, " n"]:
    """The inverse of ``np.unique(keys, axis=0, return_inverse=True)`` for rows of
    integers in [0, ``size``): each row's index among the distinct rows in lexicographic
    order."""
    keys = np.asarray(keys)
    return _grouped(keys, stable_order_rows(keys, size))[1]


def unique_rows(
    a: Float[np.ndarray, "n k"],
) -> tuple[Float[np.ndarray, "m k"], Int[np.ndarray, " n"]]:
    """``np.unique(a, axis=0, return_inverse=True)`` for rows of any numbers (the distinct
    rows in lexicographic order, and each row's index among them) by one lexsort:
    np.unique's structured sort took 1.65 s on the 655k vertices of a 1.31 M-face
    icosphere."""
    a = np.asarray(a)
    if len(a) == 0:
        return a.copy(), np.zeros(0, np.int64)
    return _grouped(a, np.lexsort(a.T[::-1]))


def _grouped(a: np.ndarray, order: Int[np.ndarray, " n"]) -> tuple[np.ndarray, np.ndarray]:
    """The distinct rows of ``a`` and each row's index among them, from ``order``, an
    order of its rows that sorts them lexicographically."""
    rows = a[order]
    new = np.ones(len(a), bool)
    new[1:] = np.any(rows[1:] != rows[:-1], axis=1)
    inverse = np.empty(len(a), np.int64)
    inverse[order] = np.cumsum(new) - 1
    return rows[new], inverse


def inverse_permutation(order: Int[np.ndarray, " n"]) -> Int[np.ndarray, " n"]:
    """``np.argsort(order)`` for a permutation ``order`` of 0..n-1: where each index went."""
    inverse = np.empty(len(order), np.int64)
    inverse[order] = np.arange(len(order))
    return inverse
