"""The kernels' order statistics give numpy's values (NaN last, even counts averaged)."""

import numpy as np
import pytest

from rbcvision.selection import median_inplace, select_kth


def _cases(rng):
    yield rng.normal(size=101).astype(np.float32)
    yield rng.normal(size=100)
    yield rng.integers(0, 5, size=64).astype(np.float32)   # many ties
    yield np.arange(50, dtype=np.float64)                   # sorted
    yield np.arange(50, dtype=np.float64)[::-1].copy()      # reversed
    yield np.full(7, 3.0)
    yield np.array([2.5])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_select_kth_is_partition(seed):
    rng = np.random.default_rng(seed)
    for a in _cases(rng):
        for k in {0, len(a) // 2, len(a) - 1}:
            work = a.copy()
            assert select_kth(work, len(a), k) == np.partition(a, k)[k]
            # partitioned around it, as np.partition leaves it
            assert np.all(work[:k] <= work[k]) and np.all(work[k + 1:] >= work[k])
            assert sorted(work) == sorted(a)


def test_select_kth_puts_nan_last():
    a = np.array([3.0, np.nan, 1.0, 2.0, np.nan])
    for k in range(5):
        want = np.partition(a, k)[k]
        got = select_kth(a.copy(), 5, k)
        assert got == want or (np.isnan(got) and np.isnan(want))


def test_select_kth_counts_only_the_first_n():
    a = np.array([5.0, 1.0, 4.0, -100.0, -100.0])
    assert select_kth(a, 3, 0) == 1.0
    assert list(a[3:]) == [-100.0, -100.0]


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int64])
def test_median_is_numpys(dtype):
    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 6, 99, 100):
        a = (rng.uniform(0, 200, size=n)).astype(dtype)
        got = median_inplace(a.copy(), n)
        # numba's np.median sums the two middle values in the array's dtype
        srt = np.sort(a)
        want = float(srt[n // 2]) if n % 2 else float(srt[n // 2 - 1] + srt[n // 2]) / 2
        assert got == want
        assert got == pytest.approx(float(np.median(a)), rel=1e-6)


def test_median_of_nothing_is_nan():
    assert np.isnan(median_inplace(np.empty(3), 0))
