"""Shared fixtures. Tests that need ../shared skip cleanly where it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# One BLAS/OpenMP thread per process, set before any test imports numpy: the tests run
# dask workers (which inherit it) beside pytest, and on two cores scipy's optimisers
# ran ~28x slower with a thread per core in every process. A user's setting wins.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


def pytest_collection_modifyitems(items):
    """Tests marked ``fork`` run first: the pipeline forks its worker process only
    while no other thread runs, and later tests (the batch tests' dask cluster)
    leave threads and child processes behind."""
    items.sort(key=lambda item: item.get_closest_marker("fork") is None)


@pytest.fixture(scope="session")
def fourslits() -> Path:
    """The real bright-field clip ``../shared/real/rbcdataset_fourslits`` (skips if absent)."""
    folder = SHARED / "real" / "rbcdataset_fourslits"
    if not folder.is_dir():
        pytest.skip("../shared/real is not present in this checkout")
    return folder


@pytest.fixture(scope="session")
def batch_client():
    """One 2-worker dask LocalCluster shared by every batch test, closed at the end."""
    from rbcvision.batch import open_client

    with open_client(workers=2) as client:
        yield client
