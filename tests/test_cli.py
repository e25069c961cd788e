"""The command line (``python -m dolfinx_pdcuf``), :func:`output.write_scene` and the progress
lines of iterative solves.

The runs use the S1 bar (docs/scenes.md: 10 x 10 x 100, 100 N tension, PD over 40 <= y <= 60)
with TE1 kinematics and delta = 2 dx, which solves in about a second.
"""

from __future__ import annotations

import json
import logging
import subprocess
import sys

import h5py
import numpy as np
import pytest
import scipy.sparse as sp
from mpi4py import MPI

import dolfinx_pdcuf  # noqa: F401  (before petsc4py)
from dolfinx_pdcuf import cli, solvers
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.io import xdmf as output

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="the command line is serial")

P = 100.0  # the S1 load (N)


def _run(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dolfinx_pdcuf", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


def test_cli_bar_coupled(tmp_path):
    """The coupled bar: results.json and the XDMF files agree with each other and with statics.

    Statics: the multipliers of each interface carry the 100 N through it (+P at y = 40, -P at
    y = 60, the sign convention of dolfinx_pdcuf.coupling.hybrid), to the KKT solve's round-off (1e-9 P).
    Files: the beam file's u_y at the tip nodes is the tip u_y of results.json (TE1 in tension:
    u_y is uniform over the section, so every tip node has it, to 1e-8 relative); the particle
    file holds dofs_pd / 3 particles; the interface files' forces sum to the reported resultants.
    """
    out = tmp_path / "tmp"
    r = _run("bar", "--kinematics", "TE1", "--horizon", "2", "--output", "tmp", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "u_y(tip)" in r.stdout and "F_y(interface 0)" in r.stdout
    res = json.loads((out / "results.json").read_text())
    q = res["quantities"]
    assert res["scene"] == "bar" and res["options"]["kinematics"] == "TE1" and res["options"]["horizon"] == 2.0
    assert q["u_y(tip)"] > 0
    np.testing.assert_allclose([q["F_y(interface 0)"], q["F_y(interface 1)"]], [P, -P], rtol=1e-9)
    assert abs(q["F_x(interface 0)"]) < 1e-9 * P and abs(q["F_z(interface 1)"]) < 1e-9 * P
    assert res["summary"]["residual_equilibrium"] < 1e-10 and res["summary"]["method"] == "kkt"
    for paths in res["files"].values():
        for p in paths:
            assert (tmp_path / p).is_file() and (tmp_path / p).stat().st_size > 0, p
    assert sorted(res["files"]) == ["bar[0]", "bar[1]", "interface_0", "interface_1", "pd_bar_pd", "results"]

    with h5py.File(out / "bar[1].h5", "r") as f:
        x, u = f["Mesh/mesh/geometry"][:], f["Function/u/0"][:]
    tip = np.isclose(x[:, 1], 100.0)
    assert tip.sum() >= 4
    np.testing.assert_allclose(u[tip, 1], q["u_y(tip)"], rtol=1e-8)
    with h5py.File(out / "pd_bar_pd.h5", "r") as f:
        assert 3 * f["geometry"].shape[0] == res["summary"]["dofs_pd"]
        assert 0 < f["fields/u"][:, 1].max() < q["u_y(tip)"]
    for k, tie in enumerate(res["interfaces"]):
        with h5py.File(out / f"interface_{k}.h5", "r") as f:
            assert f["fields/force"].shape == (tie["particles"], 3)
            np.testing.assert_allclose(f["fields/force"][:].sum(axis=0), tie["force"], atol=1e-9 * P)


def test_cli_no_pd_verbose(tmp_path):
    """Pure FE: one beam file, no interfaces; -v logs the phases on stderr.

    The tip u_y lies within 3 % below P L / (E A) = 0.01 (uniaxial tension): the clamp stops the
    Poisson contraction at y = 0, which stiffens the bar (measured: 2.1 % for TE1).
    """
    r = _run("bar", "--kinematics", "TE1", "--no-pd", "--output", str(tmp_path), "-v")
    assert r.returncode == 0, r.stderr
    assert "dolfinx_pdcuf.cli: bar (S1): building the model" in r.stderr
    assert "solving" in r.stderr
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["interfaces"] == [] and res["summary"]["dofs_pd"] == 0 and res["summary"]["method"] == "fe"
    assert sorted(res["files"]) == ["bar", "results"]
    assert (tmp_path / "bar.xdmf").is_file() and (tmp_path / "bar.h5").is_file()
    u_analytic = P * 100.0 / (1.0e4 * 100.0)
    assert 0.97 * u_analytic < res["quantities"]["u_y(tip)"] < u_analytic


def test_cli_solver_and_petsc_options(tmp_path, capsys):
    """--solver and --petsc-option reach the solve (CG + GAMG, the given tolerance); the
    interface forces still balance the load (to the iterative solve's tolerance, 1e-6 P).
    """
    code = cli.main(["bar", "--kinematics", "TE1", "--horizon", "2", "--dx", "2", "--solver", "condensed-gamg",
                     "--petsc-option", "ksp_rtol=1e-11", "--output", str(tmp_path)])
    assert code == 0
    assert "cg/gamg" in capsys.readouterr().out
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["summary"]["ksp/pc"] == "cg/gamg" and res["summary"]["iterations"] > 1
    assert res["options"]["petsc_options"] == {"ksp_rtol": "1e-11"}
    q = res["quantities"]
    np.testing.assert_allclose([q["F_y(interface 0)"], q["F_y(interface 1)"]], [P, -P], rtol=1e-6)


def test_cli_multigrid_options(tmp_path, capsys):
    """``--multigrid KEY=VALUE`` reaches the condensed-gmg route (the sweeps change the iterations) and
    results.json records it.
    """
    base = ["bar", "--kinematics", "TE1", "--dx", "2", "--solver", "condensed-gmg"]
    assert cli.main(base + ["--output", str(tmp_path / "default")]) == 0
    assert cli.main(base + ["--multigrid", "smoothing=3,1", "--multigrid", "fe_coarse=none",
                            "--output", str(tmp_path / "swept")]) == 0
    default, swept = (json.loads((tmp_path / k / "results.json").read_text()) for k in ("default", "swept"))
    assert swept["options"]["multigrid"] == {"smoothing": [3, 1], "fe_coarse": None}
    assert default["options"]["multigrid"] == {}
    assert swept["summary"]["iterations"] < default["summary"]["iterations"]
    capsys.readouterr()


@pytest.mark.parametrize("argv, message", [
    (["bar", "--multigrid", "smoothing"], "expected KEY=VALUE with a multigrid option"),
    (["bar", "--dx", "2", "--solver", "condensed-gmg", "--multigrid", "smoothing=0,2"],
     "multigrid smoothing = (0, 2); expected two whole numbers >= 1"),
    (["bar", "--dx", "2", "--solver", "condensed-gmg", "--multigrid", "levels=3"], "multigrid options ['levels']"),
    (["bar", "--dx", "2", "--solver", "kkt", "--multigrid", "smoothing=1,3"],
     "route 'kkt' does not take the option(s) ['multigrid']"),
    (["bar", "--interface", "glue"], "invalid choice: 'glue'"),
    (["beam"], "invalid choice: 'beam'"),
    (["bar", "--dx", "0"], "must be a positive finite number"),
    (["bar", "--horizon", "two"], "is not a number"),
    (["bar", "--solver", "lu"], "invalid choice: 'lu'"),
    (["bar", "--petsc-option", "ksp_rtol"], "expected KEY=VALUE"),
    (["bar", "--kinematics", "XX"], "the built-in scenes take TE<N>, L4, L9 or L16"),
])
def test_cli_bad_option(argv, message, capsys):
    """A bad option value stops with status 2 and a message naming the value and what is expected."""
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_bad_option_subprocess():
    """The same through ``python -m``: non-zero exit, the message, no traceback."""
    r = _run("bar", "--kinematics", "XX")
    assert r.returncode == 2
    assert "kinematics 'XX'" in r.stderr and "Traceback" not in r.stderr


def test_cli_failed_solve(capsys):
    """A solve that does not converge (CG stopped after 2 iterations) exits with status 1 and
    the solver's message, not a traceback.
    """
    code = cli.main(["bar", "--kinematics", "TE1", "--horizon", "2", "--dx", "2", "--solver", "condensed-gamg",
                     "--petsc-option", "ksp_max_it=2"])
    assert code == 1
    assert "solve failed" in capsys.readouterr().err


def test_write_scene_rejects_other_objects(tmp_path):
    with pytest.raises(InputError, match="expected a SceneSolution"):
        output.write_scene(object(), tmp_path)


# --------------------------------------------------------------------- progress of iterative solves
def _laplacian(n: int) -> sp.csr_array:
    return sp.csr_array(sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]))


CG = {"ksp_type": "cg", "pc_type": "none", "ksp_rtol": 1e-12}


def test_solve_progress_lines_with_fake_clock(monkeypatch, caplog):
    """A CG solve whose clock runs 1 s per reading: one line per iteration after the 2 s delay
    (iterations, relative residual, ETA) and a final "done" line; the solution is unchanged.
    """
    ticks = iter(range(10 ** 6))
    monkeypatch.setattr(solvers, "_clock", lambda: float(next(ticks)))
    caplog.set_level(logging.INFO, logger="dolfinx_pdcuf.progress")
    A, b = _laplacian(60), np.ones(60)
    x, info = solvers.solve_linear(A, b, CG, what="test system")
    lines = [r.getMessage() for r in caplog.records if r.name == "dolfinx_pdcuf.progress"]
    assert info.iterations > 5
    assert len(lines) >= info.iterations // 2
    assert all(m.startswith("test system (cg/none, 60 dofs)") for m in lines)
    assert "relative residual" in lines[0] and any("ETA" in m for m in lines)
    assert "done" in lines[-1] and f"{info.iterations} its" in lines[-1]
    np.testing.assert_allclose(A @ x, b, rtol=1e-10)


def test_solve_progress_quiet(caplog):
    """Quiet by default (no INFO logging: no monitor at all) and for quick solves with logging on."""
    A, b = _laplacian(60), np.ones(60)
    solvers.solve_linear(A, b, CG)
    solvers.solve_linear(A, b)  # direct (preonly): no iterations to report
    caplog.set_level(logging.INFO, logger="dolfinx_pdcuf.progress")
    solvers.solve_linear(A, b, CG)  # well under 2 s
    assert not [r for r in caplog.records if r.name == "dolfinx_pdcuf.progress"]
