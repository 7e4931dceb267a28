"""Order statistics for compiled kernels: the k-th smallest value and the median.

numba compiles ``np.median`` and ``np.partition`` into large trees of generic code
(``np.partition`` validates its ``kth`` with ``np.unique``, which sorts; shape
errors format their messages with string code): compiling those cost a fresh
install's first run more than the kernels that call them. These two small
selections give the same values (``np.partition``'s ordering: NaN last; the
median of an even count is ``(a + b) / 2`` of the two middle values, as
numba's ``np.median`` computes it).
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, nogil=True)
def _before(x, y):
    """``x < y`` with NaN after every number (``np.sort``'s order)."""
    return x < y or (y != y and x == x)


@njit(cache=True, nogil=True)
def select_kth(a, n, k):
    """The ``k``-th smallest (0-based) of ``a[:n]``, partitioning ``a[:n]`` in place.

    Parameters
    ----------
    a : (N,) ndarray
        Scratch values (reordered: ``a[:k]`` then holds no value after ``a[k]``,
        ``a[k + 1:n]`` none before it).
    n : int
        How many leading values of ``a`` count (``0 <= k < n <= N``).
    k : int
        Rank of the value wanted.

    Returns
    -------
    scalar
        The value of rank ``k``, as ``np.partition(a[:n], k)[k]``.
    """
    lo, hi = 0, n - 1
    while lo < hi:   # Hoare's selection (FIND), the pivot the value now at k
        x = a[k]
        i, j = lo, hi
        while i <= j:
            while _before(a[i], x):
                i += 1
            while _before(x, a[j]):
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if j < k:
            lo = i
        if k < i:
            hi = j
    return a[k]


@njit(cache=True, nogil=True)
def median_inplace(a, n):
    """Median of ``a[:n]``, reordering ``a[:n]``; as numba's ``np.median`` of ``a[:n]``.

    Returns
    -------
    float
        The middle value, or for even ``n`` the two middle values' ``(a + b) / 2``
        (summed in ``a``'s dtype, as numba's ``np.median`` does); NaN if ``n == 0``.
    """
    if n <= 0:
        return math.nan
    half = n >> 1
    if n & 1:
        return float(select_kth(a, n, half))
    lower = select_kth(a, n, half - 1)
    upper = a[half]
    for i in range(half + 1, n):   # the smallest of the upper part
        if _before(a[i], upper):
            upper = a[i]
    return (lower + upper) / 2
