"""Every demo runs (small variants) and writes its result table (STYLE.md: demos are tested)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from mpi4py import MPI

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="demos run as serial subprocesses")

DEMOS = Path(__file__).resolve().parents[1] / "demos"


def test_demo_cantilever_quick(tmp_path):
    """The CUF hierarchy moves towards the 3D solid: at B (torsion) TE1 -> TE4 -> TE8 -> L9
    errors shrink, and L9 is within 2 % of the solid at A and B (BENCHMARKS.md S2 pattern)."""
    subprocess.run([sys.executable, str(DEMOS / "demo_cantilever.py"), str(tmp_path), "--quick"],
                   check=True, timeout=600)
    rows = json.loads((tmp_path / "results.json").read_text())
    ib = {r["model"]: r for r in rows if r["scene"] == "ibeam"}
    errs_b = [abs(ib[k]["err_pct(B)"]) for k in ("TE1", "TE4", "TE8", "L9")]
    assert errs_b == sorted(errs_b, reverse=True)
    assert abs(ib["L9"]["err_pct(A)"]) < 2.0 and abs(ib["L9"]["err_pct(B)"]) < 2.0
    sq = {r["model"]: r for r in rows if r["scene"] == "square"}
    assert abs(sq["L9"]["err_pct(tip)"]) < 0.5
    assert (tmp_path / "ibeam_deflection_B.png").stat().st_size > 0
