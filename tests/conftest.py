"""Fixtures shared by the tests (those of tests/mpi included)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import scipy.sparse as sp


def _same_csr(a, b) -> bool:
    """The same CSR matrix to the bit: shape, row pointer, column indices and values."""
    a, b = sp.csr_array(a), sp.csr_array(b)
    return (a.shape == b.shape and np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)
            and np.array_equal(a.data, b.data))


@pytest.fixture
def same_csr() -> Callable[[object, object], bool]:
    """``same_csr(a, b)``: whether two sparse matrices are the same CSR arrays, to the bit."""
    return _same_csr
