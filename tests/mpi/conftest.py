"""The tests of this folder run under MPI: ``mpiexec -n 2 python -m pytest tests/mpi`` (``.ci/run`` does).

Under a plain ``pytest`` run (one rank) they are skipped: each compares the distributed solve
with the serial one, which needs at least two ranks to mean anything.
"""

from __future__ import annotations

import pytest
from mpi4py import MPI


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if MPI.COMM_WORLD.size > 1:
        return
    skip = pytest.mark.skip(reason="an MPI test: run with mpiexec -n 2 python -m pytest tests/mpi")
    for item in items:
        if "tests/mpi/" in str(item.fspath).replace("\\", "/"):
            item.add_marker(skip)
