"""Bad and extreme input to the solver funnel, the PD solve, the command line and the output writers.

Each case asserts the exact outcome: the right value against an independent expectation
(``numpy.linalg.solve`` of the same small system, scaling symmetry x(s A, s b) = x(A, b),
x(A, s b) = s x(A, b)), or the error type and the key words of its message (what was given,
what is expected, the fix), or the warning.

Systems: the 1D Laplacian tridiag(-1, 2, -1) of size 20 (SPD, cond ~ 180), a KKT matrix
[[L, 1], [1^T, 0]] (symmetric indefinite, non-singular), the Laplacian with a free end (one
zero-energy mode, singular). The values are compared with a relative tolerance of 1e-9 for
direct solves (backward error 1e-10 times cond ~ 180, with margin) and 1e-6 for CG at
``ksp_rtol = 1e-12`` (same argument, the residual measured in the preconditioned norm).
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg)
from mpi4py import MPI

import dolfinx_pdcuf as pc  # noqa: F401  (before petsc4py)
from dolfinx_pdcuf import cli, errors, solvers
from dolfinx_pdcuf.errors import InputError, SingularSystemError
from dolfinx_pdcuf.io import xdmf
from dolfinx_pdcuf.peridynamics import Box, PDBlock, PDZone, solve_static

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial solves and command line")

N = 20
L = sp.csr_array(sp.diags([-np.ones(N - 1), 2 * np.ones(N), -np.ones(N - 1)], [-1, 0, 1]))
B = np.linspace(1.0, 2.0, N)
X = np.linalg.solve(L.toarray(), B)  # the independent expectation
KKT = sp.csr_array(sp.bmat([[L, sp.csr_array(np.ones((N, 1)))], [sp.csr_array(np.ones((1, N))), None]]))
FREE = sp.csr_array(L - sp.diags(np.r_[1.0, np.zeros(N - 2), 1.0]))  # a free bar: rigid translation
CG = {"ksp_type": "cg", "pc_type": "none", "ksp_rtol": 1e-12}
ResourceError = getattr(errors, "ResourceError", SingularSystemError)
ConvergenceError = getattr(errors, "ConvergenceError", SingularSystemError)


def _close(x, ref=X, rtol=1e-9):
    np.testing.assert_allclose(x, ref, rtol=rtol, atol=rtol * np.abs(ref).max())


# ----------------------------------------------------------------------------- option values
BAD_OPTIONS = [
    ({"ksp_type": "cgg"}, r"ksp_type = 'cgg'.*did you mean 'cg'"),
    ({"pc_type": "gammg"}, r"pc_type = 'gammg'.*did you mean 'gamg'"),
    ({"pc_factor_mat_solver_type": "mumsp"}, r"'mumsp'.*did you mean 'mumps'"),
    ({"pc_factor_mat_solver_type": "umfpack"}, r"no factorisation 'umfpack'.*choose"),
    ({"ksp_type": ""}, r"ksp_type.*needs a value"),
    ({**CG, "ksp_rtol": "abc"}, r"ksp_rtol = 'abc' is not a real number"),
    ({**CG, "ksp_atol": "1e-x"}, r"ksp_atol = '1e-x' is not a real number"),
    ({**CG, "ksp_max_it": "2.5"}, r"ksp_max_it = '2.5' is not an integer"),
    ({**CG, "ksp_max_it": 0}, r"ksp_max_it = 0 is out of range.*>= 1"),
    ({**CG, "ksp_rtol": -1}, r"ksp_rtol = -1 is out of range"),
    ({**CG, "ksp_rtol": 1.5}, r"ksp_rtol = 1.5 is out of range"),
    ({**CG, "ksp_rtol": float("nan")}, r"ksp_rtol = nan is not finite"),
    ({**CG, "ksp_max_it": float("inf")}, r"ksp_max_it = inf is not finite"),
    ({**CG, "ksp_rtol": "1e-8,1e-9"}, r"ksp_rtol = '1e-8,1e-9'; expected one number"),
    ({**CG, "ksp_divtol": 0}, r"ksp_divtol = 0 is out of range"),
    ({"mat_mumps_icntl_14": "x"}, r"mat_mumps_icntl_14 = 'x' is not an integer"),
    ({"mat_mumps_cntl_1": "tiny"}, r"mat_mumps_cntl_1 = 'tiny' is not a real number"),
    ({**CG, "mg_levels_ksp_max_it": "two"}, r"mg_levels_ksp_max_it = 'two' is not an integer"),
    ({"ksp_type": ["cg"]}, r"ksp_type.*list.*expected a number, text"),
    ({1: "cg"}, r"option name 1 is not an option name"),
    ({"ksp type": "cg"}, r"'ksp type' is not an option name"),
]


@pytest.mark.parametrize("options, match", BAD_OPTIONS, ids=[str(o) for o, _ in BAD_OPTIONS])
def test_bad_option_values(options, match):
    """An invalid option value or name is an InputError naming it, before PETSc runs."""
    with pytest.raises(InputError, match=match):
        solvers.solve_linear(L, B, options)


def test_options_as_text():
    with pytest.raises(InputError, match=r"petsc_options must be a mapping.*str 'ksp_type=cg'"):
        solvers.solve_linear(L, B, "ksp_type=cg")


def test_options_as_pairs():
    """A list of (name, value) pairs is read as the mapping it spells."""
    x, info = solvers.solve_linear(L, B, [("ksp_type", "cg"), ("pc_type", "none"), ("ksp_rtol", 1e-12)])
    _close(x, rtol=1e-6)
    assert info.options["ksp_type"] == "cg" and info.iterations > 1


MISSPELT = [
    ({**CG, "ksp_rtoll": 1e-12}, "ksp_rtol"),
    ({"ksp_type": "cg", "pc_type": "gamg", "pc_gamg_treshold": 0.01}, "pc_gamg_threshold"),
    ({"mat_mumps_icntl24": 1}, "mat_mumps_icntl_24"),
    ({**CG, "ksp_max_itt": 5}, "ksp_max_it"),
]


@pytest.mark.parametrize("options, closest", MISSPELT, ids=[c for _, c in MISSPELT])
def test_misspelt_option_names(options, closest):
    """A name PETSc never read, close to a known one: InputError naming both (PETSc itself ignores it)."""
    bad = next(k for k in options if k not in ("ksp_type", "pc_type", "ksp_rtol"))
    with pytest.raises(InputError, match=rf"{bad}.*never read.*did you mean '{closest}'"):
        solvers.solve_linear(L, B, options)


def test_unknown_unused_option_warns_and_solves():
    with pytest.warns(UserWarning, match=r"never read option 'zzz_frobnicate'"):
        x, _ = solvers.solve_linear(L, B, {"zzz_frobnicate": 3})
    _close(x)


def test_known_option_of_another_solver_warns():
    """pc_gamg_threshold with the direct default has no effect: said, and the answer is right."""
    with pytest.warns(UserWarning, match=r"did not use option 'pc_gamg_threshold'.*preonly/lu"):
        x, _ = solvers.solve_linear(L, B, {"pc_gamg_threshold": 0.01})
    _close(x)


def test_route_defaults_give_no_warning():
    """The MUMPS options the direct default carries are idle under CG: no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        x, info = solvers.solve_linear(L, B, CG)
    _close(x, rtol=1e-6)
    assert info.iterations > 1


def test_leading_dash_keys_are_used():
    """``-ksp_type`` is read as ``ksp_type`` (the command-line spelling), not silently dropped."""
    x, info = solvers.solve_linear(L, B, {"-ksp_type": "cg", "-pc_type": "none", "-ksp_rtol": 1e-12})
    _close(x, rtol=1e-6)
    assert info.options["ksp_type"] == "cg" and info.iterations > 1


def test_text_and_bool_values():
    x, info = solvers.solve_linear(L, B, {"ksp_type": "cg", "pc_type": "jacobi", "ksp_rtol": "1e-12",
                                          "ksp_initial_guess_nonzero": False})
    _close(x, rtol=1e-6)
    assert info.iterations > 1


# ----------------------------------------------------------------------------- KSP reasons
def test_iteration_limit_named():
    """CG stopped by ksp_max_it: the reason by name and the fix, no 'singular' diagnosis."""
    with pytest.raises(ConvergenceError, match=r"KSP_DIVERGED_ITS.*ksp_max_it = 2") as e:
        solvers.solve_linear(L, B, {**CG, "ksp_max_it": 2})
    assert "supports" not in str(e.value)


def test_indefinite_matrix_under_cg():
    """The KKT matrix is indefinite (not singular): CG stops with KSP_DIVERGED_INDEFINITE_MAT."""
    with pytest.raises(ConvergenceError, match=r"KSP_DIVERGED_INDEFINITE_MAT.*minres or gmres") as e:
        solvers.solve_linear(KKT, np.ones(N + 1), CG)
    assert "singular" not in str(e.value)


def test_indefinite_preconditioner_under_cg():
    A = sp.csr_array(np.array([[1.0, 2.0, 0.0], [2.0, -1.0, 1.0], [0.0, 1.0, 3.0]]))
    with pytest.raises(ConvergenceError, match=r"KSP_DIVERGED_INDEFINITE_PC.*SPD"):
        solvers.solve_linear(A, np.ones(3), {"ksp_type": "cg", "pc_type": "jacobi"})


def test_divergence_tolerance():
    with pytest.raises(ConvergenceError, match=r"KSP_DIVERGED_DTOL.*divtol"):
        solvers.solve_linear(L, B, {"ksp_type": "richardson", "pc_type": "none", "ksp_richardson_scale": 2.0})


def test_kkt_with_minres_is_right():
    """The fix the indefinite message names works: MINRES solves the KKT system."""
    ref = np.linalg.solve(KKT.toarray(), np.ones(N + 1))
    x, _ = solvers.solve_linear(KKT, np.ones(N + 1), {"ksp_type": "minres", "pc_type": "none", "ksp_rtol": 1e-12})
    _close(x, ref, rtol=1e-6)


def test_icc_with_mumps_default_is_right():
    """pc_type icc: the direct default's MUMPS solver type (MUMPS has no ICC) is dropped, PETSc's ICC runs."""
    x, info = solvers.solve_linear(L, B, {"ksp_type": "cg", "pc_type": "icc", "ksp_rtol": 1e-12})
    _close(x, rtol=1e-6)
    assert "pc_factor_mat_solver_type" not in info.options


def test_ilu_zero_pivot_is_not_called_singular():
    """ILU on the KKT matrix with the multiplier first (a zero first pivot) fails; the matrix is not singular."""
    p = np.r_[N, np.arange(N)]
    K = sp.csr_array(KKT[p][:, p])
    with pytest.raises(ConvergenceError, match=r"incomplete factorisation.*zero pivot.*says nothing about "
                                                r"singularity"):
        solvers.solve_linear(K, np.ones(N + 1), {"ksp_type": "gmres", "pc_type": "ilu"})


def test_gmres_icc_on_kkt_is_right():
    """GMRES + ICC (PETSc shifts ICC to positive definite) solves the indefinite KKT system."""
    ref = np.linalg.solve(KKT.toarray(), np.ones(N + 1))
    x, _ = solvers.solve_linear(KKT, np.ones(N + 1), {"ksp_type": "gmres", "pc_type": "icc", "ksp_rtol": 1e-12})
    _close(x, ref, rtol=1e-6)


def test_loose_user_rtol_is_accepted():
    """An iterative solve to the user's ksp_rtol = 1e-6 is returned (backward error judged against it):
    the 2D Laplacian on a 20 x 20 grid (cond ~ 180), so the error is within 1e-6 x 180 x 10 of the exact.
    """
    T = sp.csr_array(sp.kron(L, sp.eye(N)) + sp.kron(sp.eye(N), L))
    b = np.ones(N * N)
    ref = sp.linalg.spsolve(sp.csc_array(T), b)
    x, info = solvers.solve_linear(T, b, {"ksp_type": "cg", "pc_type": "jacobi", "ksp_rtol": 1e-6},
                                   max_refinements=0)
    _close(x, ref, rtol=2e-3)
    assert 1e-10 < info.residual <= 1e-6


# ----------------------------------------------------------------------------- singular / resources
def test_free_bar_is_singular():
    with pytest.raises(SingularSystemError, match=r"singular.*null pivot"):
        solvers.solve_linear(FREE, B - B.mean())


def test_zero_row_is_singular_with_petsc_lu():
    """A row and column without entries (an unconnected dof): PETSc's LU gets an explicit zero
    diagonal entry and reports the zero pivot, not 'missing diagonal entries'.
    """
    Z = sp.lil_array(L)
    Z[3, :] = 0.0
    Z[:, 3] = 0.0
    with pytest.raises(SingularSystemError, match=r"singular.*zero pivot"):
        solvers.solve_linear(sp.csr_array(Z), B, {"pc_factor_mat_solver_type": "petsc"})


def test_zero_row_is_singular_with_mumps():
    Z = sp.lil_array(L)
    Z[3, :] = 0.0
    Z[:, 3] = 0.0
    with pytest.raises(SingularSystemError, match=r"singular.*null pivot"):
        solvers.solve_linear(sp.csr_array(Z), B)


@pytest.mark.parametrize("icntl14", [-50, -90])
def test_mumps_workspace_is_retried(icntl14):
    """A too small MUMPS workspace (INFOG(1) = -9) is retried with ICNTL(14) raised: the right answer."""
    T = sp.csr_array(sp.kron(L, sp.eye(N)) + sp.kron(sp.eye(N), L))
    b = np.ones(N * N)
    ref = sp.linalg.spsolve(sp.csc_array(T), b)
    x, info = solvers.solve_linear(T, b, {"mat_mumps_icntl_14": icntl14})
    _close(x, ref)
    assert info.retries >= 1 and int(info.options["mat_mumps_icntl_14"]) > 0


def test_mumps_memory_limit():
    """ICNTL(23) = 1 MB for a 6,400-dof 2D Laplacian: INFOG(1) = -19, a ResourceError naming ICNTL(23)."""
    T = sp.csr_array(sp.kron(sp.diags([-np.ones(79), 2 * np.ones(80), -np.ones(79)], [-1, 0, 1]), sp.eye(80))
                     + sp.kron(sp.eye(80), sp.diags([-np.ones(79), 2 * np.ones(80), -np.ones(79)], [-1, 0, 1])))
    with pytest.raises(ResourceError, match=r"INFOG\(1\) = -19.*mat_mumps_icntl_23"):
        solvers.solve_linear(T, np.ones(T.shape[0]), {"mat_mumps_icntl_23": 1})


# ----------------------------------------------------------------------------- the system itself
@pytest.mark.parametrize("where", ["A", "b"])
def test_non_finite_input(where):
    A = sp.csr_array(L, copy=True)
    b = B.copy()
    if where == "A":
        A.data[5] = np.nan
    else:
        b[2] = np.inf
    with pytest.raises(InputError, match=rf"{where} has 1 non-finite entries"):
        solvers.solve_linear(A, b)


def test_column_vector_rhs():
    x, _ = solvers.solve_linear(L, B.reshape(-1, 1))
    _close(x)


def test_dense_matrix():
    x, _ = solvers.solve_linear(L.toarray(), B)
    _close(x)


def test_complex_matrix():
    with pytest.raises(InputError, match=r"A is complex.*real"):
        solvers.solve_linear(sp.csr_array(L * (1 + 1j)), B)


def test_wrong_rhs_length():
    with pytest.raises(InputError, match=r"do not match.*\(n,\)"):
        solvers.solve_linear(L, B[:-1])


def test_non_square():
    with pytest.raises(InputError, match=r"do not match.*square"):
        solvers.solve_linear(sp.csr_array(np.ones((3, 4))), np.ones(3))


@pytest.mark.parametrize("s", [1e-60, 1e60])
def test_units_do_not_matter_cg(s):
    """x(s A, s b) = x(A, b) for CG: PETSc's absolute tolerance 1e-50 no longer stops a solve at 1e-60."""
    x, info = solvers.solve_linear(L * s, B * s, CG)
    _close(x, rtol=1e-6)
    assert info.iterations > 1


@pytest.mark.parametrize("s", [1e-200, 1e200])
def test_units_do_not_matter_direct(s):
    x, _ = solvers.solve_linear(L, B * s)
    _close(x, X * s)


def test_zero_rhs():
    x, _ = solvers.solve_linear(L, np.zeros(N))
    assert np.array_equal(x, np.zeros(N))


def test_empty_system():
    x, info = solvers.solve_linear(sp.csr_array((0, 0)), np.zeros(0))
    assert x.shape == (0,) and info.num_dofs == 0


@pytest.mark.parametrize("kwargs, match", [
    ({"rtol_check": 0.0}, r"rtol_check = 0.0"),
    ({"rtol_check": -1e-10}, r"rtol_check = -1e-10"),
    ({"max_refinements": -1}, r"max_refinements = -1"),
    ({"block_size": 3}, r"block_size = 3 does not divide the 20 dofs"),
    ({"near_nullspace": np.ones((2, 7))}, r"near_nullspace has shape \(2, 7\)"),
    ({"petsc_options_prefix": "-bad"}, r"petsc_options_prefix = '-bad'.*without a leading '-'"),
    ({"petsc_options_prefix": 7}, r"petsc_options_prefix = 7"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(InputError, match=match):
        solvers.solve_linear(L, B, **kwargs)


def test_unusual_prefix_is_used():
    """Any prefix text PETSc accepts works: the CG options below are read (iterations > 1)."""
    x, info = solvers.solve_linear(L, B, CG, petsc_options_prefix="my prefix_")
    _close(x, rtol=1e-6)
    assert info.iterations > 1


# ----------------------------------------------------------------------------- PD stand-alone solve
@pytest.fixture(scope="module")
def pd_bar():
    """A 1 x 0.3 x 0.3 PD bar (dx = 0.1, m = 3): pulled by 1 N/area at x+, held at x-."""
    block = PDBlock(PDZone(Box((0, 0, 0), (1.0, 0.3, 0.3)), dx=0.1, E=1.0e3, m=3.0, name="bar"))
    F = block.traction("x+", (1.0, 0, 0))
    fixed = block.prescribe(block.surface_layer("x-"), (0.0, 0.0, 0.0))
    return block, F, fixed


@pytest.mark.parametrize("options, error, match", [
    ({"ksp_rtoll": 1e-9}, InputError, r"ksp_rtoll.*did you mean 'ksp_rtol'"),
    ({"ksp_type": "cgg"}, InputError, r"ksp_type = 'cgg'.*did you mean 'cg'"),
    ({"ksp_max_it": 1}, ConvergenceError, r"KSP_DIVERGED_ITS.*ksp_max_it = 1"),
    ({"ksp_rtol": "x"}, InputError, r"ksp_rtol = 'x' is not a real number"),
])
def test_pd_solve_options(pd_bar, options, error, match):
    block, F, fixed = pd_bar
    with pytest.raises(error, match=match):
        solve_static(block, F, fixed, petsc_options=options)


def test_pd_solve_default_units(pd_bar):
    """Scaling the load by 1e-60 scales U by 1e-60 (the KSP's absolute tolerance is relative to the load)."""
    block, F, fixed = pd_bar
    u1 = solve_static(block, F, fixed)
    u2 = solve_static(block, F * 1e-60, fixed)
    np.testing.assert_allclose(u2 * 1e60, u1, rtol=1e-6, atol=1e-6 * np.abs(u1).max())


# ----------------------------------------------------------------------------- command line
def _cli(argv, capsys):
    try:
        code = cli.main(argv)
    except SystemExit as e:
        code = e.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_output_is_a_file(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    code, out, err = _cli(["bar", "--no-pd", "--kinematics", "TE1", "--output", str(f)], capsys)
    assert code == 2 and "is a file" in err and "solving" not in err


def test_cli_output_under_a_file(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    code, out, err = _cli(["bar", "--no-pd", "--kinematics", "TE1", "--output", str(f / "sub")], capsys)
    assert code == 2 and "cannot create" in err


def test_cli_output_parents_created(tmp_path, capsys):
    """A missing parent folder is created; the tip u_y is P L / (E A) = 0.01 to 3 % (see test_cli)."""
    out_dir = tmp_path / "a" / "b"
    code, out, err = _cli(["bar", "--no-pd", "--kinematics", "TE1", "--output", str(out_dir)], capsys)
    assert code == 0, err
    res = json.loads((out_dir / "results.json").read_text())
    assert 0.97e-2 < res["quantities"]["u_y(tip)"] < 1e-2


def test_cli_table_printed_when_writing_fails(tmp_path, capsys, monkeypatch):
    """A failure while writing (here: disk full) still prints the results table, then exits with 1."""
    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(xdmf, "write_scene", full)
    code, out, err = _cli(["bar", "--no-pd", "--kinematics", "TE1", "--output", str(tmp_path / "o")], capsys)
    assert code == 1 and "u_y(tip)" in out and "could not write" in err and "No space left" in err


@pytest.mark.parametrize("option, code, match", [
    ("ksp_type=cgg", 2, "did you mean 'cg'"),
    ("ksp_rtoll=1e-9", 2, "did you mean 'ksp_rtol'"),
    ("ksp_rtol=abc", 2, "ksp_rtol = 'abc' is not a real number"),
    ("ksp_max_it=2", 1, "KSP_DIVERGED_ITS"),
])
def test_cli_petsc_options(option, code, match, capsys):
    got, out, err = _cli(["bar", "--kinematics", "TE1", "--horizon", "2", "--dx", "2", "--solver",
                          "condensed-gamg", "--petsc-option", option], capsys)
    assert got == code and match in err and "Traceback" not in err


# ----------------------------------------------------------------------------- output writers
@pytest.fixture(scope="module")
def beam_solution():
    sec = pc.CrossSection.rectangle(10, 10, pc.IsotropicMaterial(1.0e4, 0.25), element="L4", n=(1, 1))
    beam = pc.Beam(sec, "TE1", pc.AxialMesh.uniform(0, 100, 2, "B2"))
    model = pc.BeamModel([beam], [pc.Clamp(0.0)], [pc.SurfaceTraction(100.0, None, total_force=(0, 0, -1.0))])
    return model.solve()


def test_write_beam_folder_is_a_file(beam_solution, tmp_path):
    f = tmp_path / "taken"
    f.write_text("x")
    with pytest.raises(InputError, match=r"folder .*taken.* is a file"):
        xdmf.write_beam_xdmf(beam_solution, f)


def test_write_beam_folder_none(beam_solution):
    with pytest.raises(InputError, match=r"folder = None.*expected a path"):
        xdmf.write_beam_xdmf(beam_solution, None)


def test_write_beam_unsolved_model(beam_solution, tmp_path):
    with pytest.raises(InputError, match=r"expected a BeamSolution, got BeamModel.*solve\(\)"):
        xdmf.write_beam_xdmf(beam_solution.model, tmp_path)


def test_write_beam_unknown_beam(beam_solution, tmp_path):
    with pytest.raises(InputError, match=r"'nope'"):
        xdmf.write_beam_xdmf(beam_solution, tmp_path, beams=["nope"])


def test_write_beam_format_as_text(beam_solution, tmp_path):
    """formats="xdmf" (one name, not a tuple) writes the XDMF file."""
    written = xdmf.write_beam_xdmf(beam_solution, tmp_path, formats="xdmf")
    name = beam_solution.model.beams[0].name
    assert [p.suffix for p in written[name]] == [".xdmf", ".h5"] and all(p.is_file() for p in written[name])


def test_write_particles_path_is_a_folder(tmp_path):
    d = tmp_path / "p.xdmf"
    d.mkdir()
    with pytest.raises(InputError, match=r"is a folder"):
        xdmf.write_particles_xdmf(d, np.zeros((2, 3)))


def test_write_particles_parent_is_a_file(tmp_path):
    f = tmp_path / "taken"
    f.write_text("x")
    with pytest.raises(InputError, match=r"folder .*taken' is a file"):
        xdmf.write_particles_xdmf(f / "p.xdmf", np.zeros((2, 3)))


def test_write_particles_path_wrong_type():
    with pytest.raises(InputError, match=r"path = 3.*expected a path"):
        xdmf.write_particles_xdmf(3, np.zeros((2, 3)))


def test_write_solid_wrong_type(tmp_path):
    with pytest.raises(InputError, match=r"expected a SolidSolution.*got dict"):
        xdmf.write_solid_xdmf({}, tmp_path / "s.xdmf")


def test_write_hybrid_wrong_type(beam_solution, tmp_path):
    with pytest.raises(InputError, match=r"expected a HybridSolution.*got BeamSolution.*write_beam_xdmf"):
        xdmf.write_hybrid_xdmf(beam_solution, tmp_path)


def test_write_vectors_mismatch(tmp_path):
    with pytest.raises(InputError, match=r"3 rows, expected one per point \(2\)"):
        xdmf.write_vectors(tmp_path / "v.xdmf", np.zeros((2, 3)), np.ones((3, 3)))


def test_exports():
    assert "ResourceError" in pc.__all__ and "ConvergenceError" in pc.__all__
    assert issubclass(pc.ResourceError, SingularSystemError) and not issubclass(pc.ResourceError, InputError)
