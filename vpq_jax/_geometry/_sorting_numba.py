"""numba kernel of `_sorting`: the counting sort."""

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def counting_order(keys, size):
    """The stable sort permutation of ``keys`` (integers in [0, ``size``), checked by the
    caller): each key's slot is the count of smaller keys plus that of equal keys before
    it."""
    start = np.zeros(size + 1, np.int64)
    for i in range(len(keys)):
        start[keys[i] + 1] += 1
    for v in range(size):
        start[v + 1] += start[v]
    out = np.empty(len(keys), np.int64)
    for i in range(len(keys)):
        k = keys[i]
        out[start[k]] = i
        start[k] += 1
    return out
