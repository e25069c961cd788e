"""The coupled model on several MPI ranks against the same model on one (run: mpiexec -n 2 python -m pytest tests/mpi).

Every test builds the scene twice on each rank: on ``MPI.COMM_SELF`` (the serial computation)
and on ``MPI.COMM_WORLD`` (the system distributed over the ranks), solves both by the same
route and compares displacements, multipliers and the scene's reported quantities.

Tolerances: 1e-10 relative (2-norms) for S1 on every route. The thin-walled quick S2 and
S3 are solved with the refinement in extended precision (``refine``; on by default for the
direct routes) and compared at 1e-11: without it their solves carry cond(K) times the
round-off of a factorisation whose pivot order depends on the number of ranks, a few 1e-10
(measured: 1e-10 - 1.1e-9 between 1 and 2 ranks), and with it 1.7e-14 - 4.2e-13.
"""

from __future__ import annotations

import os
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from mpi4py import MPI

from dolfinx_pdcuf.coupling.layout import DofLayout, grid_slabs
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import bar_scene, ibeam_scene, panel_scene

WORLD = MPI.COMM_WORLD
ROOT = Path(__file__).resolve().parents[2]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    n = float(np.linalg.norm(b))
    return float(np.linalg.norm(a - b)) / (n if n > 0 else 1.0)


def _compare(case, route: str, tol: float, **solve_kw) -> dict[str, float]:
    ref = build(case.scene, MPI.COMM_SELF).solve(route=route, **solve_kw)
    model = build(case.scene, WORLD)
    sol = model.solve(route=route, **solve_kw)
    pts = np.array(list(case.points.values()))
    out = {"U": _rel(sol.hybrid.U, ref.hybrid.U), "lambda": _rel(sol.hybrid.lam, ref.hybrid.lam),
           "points": _rel(sol.fe.displacement(pts), ref.fe.displacement(pts))}
    assert sol.hybrid.info.route == route
    assert max(out.values()) <= tol, (route, out)
    # the solution is the same on every rank (gathered)
    assert WORLD.allreduce(float(np.abs(sol.hybrid.U - WORLD.bcast(sol.hybrid.U)).max()), op=MPI.MAX) == 0.0
    return out


@pytest.mark.parametrize("route", ["kkt", "condensed", "condensed-gamg", "condensed-gmg"])
def test_s1_every_route_matches_serial(route: str) -> None:
    _compare(bar_scene("L9"), route, 1e-10)


def test_multigrid_smoothing_reaches_the_distributed_solve() -> None:
    """The multigrid option ``smoothing`` on N ranks: the serial solution, and the iterations it takes there."""
    case = bar_scene("L9")
    sweeps = {"multigrid": {"smoothing": (3, 1)}}
    _compare(case, "condensed-gmg", 1e-10, **sweeps)
    its = {k: build(case.scene, c).solve(route="condensed-gmg", **kw).hybrid.info.solve.iterations
           for k, c, kw in (("serial", MPI.COMM_SELF, sweeps), ("world", WORLD, sweeps), ("default", WORLD, {}))}
    assert its["world"] == its["serial"] != its["default"], its


@pytest.mark.parametrize("route", ["kkt", "condensed-gmg"])
def test_quick_s2_matches_serial(route: str) -> None:
    # refined in extended precision (the default for "kkt", asked for "condensed-gmg")
    _compare(ibeam_scene("L9", dx=2.0), route, 1e-11, refine=True)


@pytest.mark.parametrize("route", ["kkt", "condensed", "condensed-gmg"])
def test_quick_s3_matches_serial(route: str) -> None:
    # the thinnest walls: unrefined, 1 and 2 ranks differ by 3e-10 - 1.1e-9 (the pivot order
    # of MUMPS, CG's stopping point); refined by 6.7e-14 - 4.2e-13
    _compare(panel_scene("L9", dx=2.0), route, 1e-11, refine=True)


@pytest.mark.parametrize("route", ["kkt", "condensed-gmg"])
def test_s1_with_a_ghost_completed_lps_zone_matches_serial(route: str) -> None:
    # an LPS zone (nu = 0.33, the ghost surface) is assembled whole on every rank, each keeping its rows
    _compare(bar_scene("L9", dx=2.0, nu=0.33, layout="cell", pd_material={"model": "lps", "surface": "ghost"}),
             route, 1e-10)


def test_no_rank_forms_a_whole_neighbour_table() -> None:
    """On N ranks as on one, a route's solve reads the PD zones' neighbour tables by rows (formed from the
    grid's index map a block at a time where they are read): no rank holds a whole table.
    """
    model = build(bar_scene("L9").scene, WORLD)
    for route in ("kkt", "condensed-gmg"):
        model.solve(route=route)
        assert not any(b.neighbours.stored for b in model.hybrid.blocks), route


def test_the_system_is_distributed_by_rows() -> None:
    """Each rank holds only its own rows of K, and together they are all of them, once."""
    model = build(bar_scene("L9").scene, WORLD).hybrid
    system = model.system()
    lay = system.layout
    assert system.K_local.shape == (lay.n_local, model.num_dofs)
    assert WORLD.allreduce(lay.n_local) == model.num_dofs
    assert 0 < lay.n_local < model.num_dofs
    owned = np.concatenate(WORLD.allgather(lay.owned))
    assert np.array_equal(np.sort(owned), np.arange(model.num_dofs))
    K = build(bar_scene("L9").scene, MPI.COMM_SELF).hybrid.stiffness()
    assert abs(system.K_local - K[lay.owned]).max() <= 1e-12 * abs(K).max()


def test_condensed_rows_split_as_petsc_holds_them() -> None:
    """condensed(split=True): each rank's rows of Kc in a diagonal block (own columns, local numbers) and an
    off-diagonal one (PETSc numbers) that are exactly the natural rows; the Galerkin product of the split rows
    equals that of the natural rows; PETSc's matrix of them (AIJ, and SBAIJ: the upper triangle) leaves the rows
    intact (it renumbers a copy).
    """
    from dolfinx_pdcuf.coupling.multigrid import hybrid_prolongations
    from dolfinx_pdcuf.coupling.system import SplitRows, petsc_from_rows, petsc_symmetric_from_rows

    model = build(ibeam_scene("L9", dx=2.0).scene, WORLD).hybrid
    system = model.system()
    Z, indep, lay, Kc, Fc = system.condensed()
    *_, Ks, _ = system.condensed(split=True)
    assert isinstance(Ks, SplitRows) and Ks.diag.shape == (lay.n_local, lay.n_local)
    assert Ks.off.nnz > 0 and Ks.nnz == Kc.nnz
    foreign = (Ks.off.indices < lay.lo) | (Ks.off.indices >= lay.hi)
    assert foreign.all()  # no own column in the off-diagonal block
    assert abs(Ks.natural() - Kc).max() == 0.0
    off_cols = Ks.off.indices.copy()
    M = petsc_from_rows(Ks, lay, lay, block_size=3)
    assert np.array_equal(Ks.off.indices, off_cols)
    x, y = M.createVecs()
    x.array[:] = np.arange(lay.lo, lay.hi) % 7 - 3.0
    M.mult(x, y)
    xn = lay.gather(x)
    np.testing.assert_allclose(y.array, Kc @ xn, rtol=1e-13, atol=1e-13 * abs(Kc).max())
    M.destroy()
    # the upper triangle only (SBAIJ), from the split rows and from the natural ones: the same products
    for rows in (Ks, Kc):
        S = petsc_symmetric_from_rows(rows, lay)
        assert S.getType() == "mpisbaij"
        S.mult(x, y)
        np.testing.assert_allclose(y.array, Kc @ xn, rtol=1e-13, atol=1e-13 * abs(Kc).max())
        np.testing.assert_array_equal(S.getDiagonal().array, np.asarray(Kc[np.arange(lay.n_local), lay.owned]).ravel())
        S.destroy()
    assert np.array_equal(Ks.off.indices, off_cols)
    Ps, _ = hybrid_prolongations(model, indep=indep)
    A_split, coarse = system.galerkin(Ks, Ps[0], lay)
    A_nat, _ = system.galerkin(Kc, Ps[0], lay)
    assert abs(A_split - A_nat).max() <= 1e-13 * abs(A_nat).max()
    # the coarse rows as PETSc holds them (what the multigrid hands over): the same rows, split
    A_both, _ = system.galerkin(Ks, Ps[0], lay, split=True)
    assert isinstance(A_both, SplitRows) and A_both.diag.shape == (coarse.n_local, coarse.n_local)
    assert abs(A_both.natural() - A_split).max() <= 1e-13 * abs(A_nat).max()
    # the prolongation by rows (each rank forms its own and its ghost columns' rows only): the same coarse
    # layout and rows, to the bit
    from dolfinx_pdcuf.coupling.multigrid import hybrid_prolongation_rows

    Ls, _ = hybrid_prolongation_rows(model, indep=indep)
    for A in (Ks, Kc):
        got, c_got = system.galerkin(A, Ls[0], lay)
        ref, c_ref = system.galerkin(A, Ps[0], lay)
        assert np.array_equal(c_got.owner, c_ref.owner)
        assert (got != ref).nnz == 0


def test_condensed_rows_in_triangles_for_sbaij(same_csr) -> None:
    """condensed(triangles=True): each rank's rows of Kc as SBAIJ holds them (the upper triangle in the rank's own
    columns, local and sorted; its entries in other ranks' columns; no lower triangle), from which natural() forms
    exactly the natural rows; the MPISBAIJ made of them, the operator on their arrays and the coarse operator of
    their Galerkin product (formed from the upper triangle, and given as one too) equal those of the natural rows.
    """
    from petsc4py import PETSc

    from dolfinx_pdcuf.coupling.multigrid import hybrid_prolongations
    from dolfinx_pdcuf.coupling.system import SBAIJOperator, TriangleRows, petsc_symmetric_from_rows
    from dolfinx_pdcuf.solvers import norm_inf

    model = build(ibeam_scene("L9", dx=2.0).scene, WORLD).hybrid
    system = model.system()
    Z, indep, lay, Kc, Fc = system.condensed()
    *_, Kt, _ = system.condensed(split=True, triangles=True)
    kc = sp.coo_array(Kc)
    n_upper = int((lay.petsc[kc.col] >= lay.lo + kc.row).sum())  # this rank's rows' upper entries (PETSc order)
    assert isinstance(Kt, TriangleRows) and Kt.nnz == n_upper and Kt.upper.has_sorted_indices
    np.testing.assert_allclose(Kt.abs_row_sums, abs(Kc).sum(axis=1), rtol=1e-14)
    assert Kt.upper.shape == (lay.n_local, lay.n_local) and Kt.ghost.has_sorted_indices
    own = np.repeat(np.arange(lay.n_local), np.diff(Kt.upper.indptr))
    assert np.all(Kt.upper.indices >= own) and np.all((Kt.ghost.indices >= lay.hi))
    assert abs(Kt.natural() - Kc).max() <= 1e-14 * abs(Kc).max()  # the lower part from the upper one
    assert WORLD.allreduce(Kt.ghost.nnz) > 0  # some upper entries in another rank's columns
    x = PETSc.Vec().createMPI((lay.n_local, lay.n), comm=WORLD)
    x.array[:] = np.arange(lay.lo, lay.hi) % 7 - 3.0
    want = Kc @ lay.gather(x)  # this rank's rows
    scale = WORLD.allreduce(abs(Kc).max(), op=MPI.MAX)
    ys = []
    for in_place, kind in ((False, "mpisbaij"), (True, "python")):
        S = petsc_symmetric_from_rows(Kt, lay, in_place=in_place)
        assert S.getType() == kind and S.isSymmetricKnown() == (True, True)
        assert norm_inf(S) == pytest.approx(WORLD.allreduce(abs(Kc).sum(axis=1).max(), op=MPI.MAX), rel=1e-13)
        y, v = S.createVecLeft(), S.createVecLeft()
        S.mult(x, y)
        np.testing.assert_allclose(y.array, want, rtol=1e-13, atol=1e-13 * scale)
        S.multTranspose(x, y)
        np.testing.assert_allclose(y.array, want, rtol=1e-13, atol=1e-13 * scale)
        v.array[:] = 1.0
        S.multAdd(x, v, y)
        np.testing.assert_allclose(y.array, want + 1.0, rtol=1e-13, atol=1e-13 * scale)
        S.multAdd(x, y, y)  # in place: y = y + A x
        np.testing.assert_allclose(y.array, 2.0 * want + 1.0, rtol=1e-13, atol=1e-13 * scale)
        np.testing.assert_array_equal(S.getDiagonal().array, Kc[np.arange(lay.n_local), lay.owned])
        ksp = PETSc.KSP().create(WORLD)  # CG + Jacobi: the same iterates
        ksp.setOperators(S)
        ksp.setType("cg")
        ksp.getPC().setType("jacobi")
        ksp.setTolerances(rtol=1e-8, max_it=50)
        u = S.createVecRight()
        ksp.solve(x, u)
        ys.append((ksp.getIterationNumber(), u.array.copy()))
        for o in (S, y, v, u, ksp):
            o.destroy()
    assert ys[0][0] == ys[1][0] and np.allclose(ys[0][1], ys[1][1], rtol=1e-10, atol=1e-12 * abs(ys[0][1]).max())
    op = SBAIJOperator(Kt)  # the diagonal block on the condensation's own arrays
    assert op.n_ghost == np.unique(Kt.ghost.indices).size and op.diag.getAttr("__csr__")[2] is Kt.upper.data
    x.destroy()
    Ps, _ = hybrid_prolongations(model, indep=indep)
    A_tri, _ = system.galerkin(Kt, Ps[0], lay, split=True)
    A_nat, _ = system.galerkin(Kc, Ps[0], lay)
    assert isinstance(A_tri, TriangleRows)
    assert abs(A_tri.natural() - A_nat).max() <= 1e-13 * abs(A_nat).max()
    np.testing.assert_allclose(A_tri.abs_row_sums, abs(A_tri.natural()).sum(axis=1), rtol=1e-13)
    # without the row sums (the multigrid's levels): half of C1 transposed, only upper entries sent,
    # the same upper triangle to the bit on every rank
    A_half, _ = system.galerkin(Kt, Ps[0], lay, split=True, row_sums=False)
    assert A_half.abs_row_sums is None
    assert all(same_csr(getattr(A_tri, part), getattr(A_half, part)) for part in ("upper", "ghost"))
    # the prolongation by rows, as the multigrid forms it: the same upper triangle to the bit
    from dolfinx_pdcuf.coupling.multigrid import hybrid_prolongation_rows

    Ls, _ = hybrid_prolongation_rows(model, indep=indep)
    A_rows, _ = system.galerkin(Kt, Ls[0], lay, split=True, row_sums=False)
    assert all(same_csr(getattr(A_rows, part), getattr(A_half, part)) for part in ("upper", "ghost"))
    with pytest.raises(ValueError, match="TriangleRows"):
        petsc_symmetric_from_rows(Kt, lay, sbaij=False)


@pytest.mark.parametrize("owners", ["all on rank 0", "interleaved", "last rank holds the tail"])
def test_the_sbaij_operator_equals_mpisbaij_for_any_ownership(owners: str) -> None:
    """SBAIJOperator and the MPISBAIJ of the same TriangleRows: the same products and diagonal when a rank owns
    nothing, when the dofs of the ranks interleave in the natural order, and when one rank owns a tail.
    """
    from dolfinx_pdcuf.coupling.system import petsc_symmetric_from_rows, split_rows

    n = 40
    rng = np.random.default_rng(1)
    A = sp.random_array((n, n), density=0.2, rng=rng, format="csr")
    A = sp.csr_array(A + A.T + 10.0 * sp.eye_array(n))
    A.sort_indices()
    owner = {"all on rank 0": np.zeros(n, dtype=int), "interleaved": np.arange(n) % WORLD.size,
             "last rank holds the tail": (np.arange(n) >= 30).astype(int) * (WORLD.size - 1)}[owners]
    lay = DofLayout(WORLD, owner)
    rows = sp.csr_array(A[lay.owned])
    rows.sort_indices()
    T = split_rows(rows, lay, triangles=True)
    for in_place, kind in ((True, "python"), (False, "mpisbaij")):
        S = petsc_symmetric_from_rows(T, lay, in_place=in_place)
        assert S.getType() == kind
        x, y = S.createVecRight(), S.createVecLeft()
        x.array[:] = np.arange(lay.lo, lay.hi) + 1.0
        S.mult(x, y)
        np.testing.assert_allclose(y.array, (A @ lay.gather(x))[lay.owned], rtol=1e-14, atol=1e-12)
        np.testing.assert_array_equal(S.getDiagonal().array, A.diagonal()[lay.owned])
        for o in (S, x, y):
            o.destroy()


def test_layout_gather_and_slabs() -> None:
    owner = np.array([1, 0, 1, 0, 0, 1]) % WORLD.size
    lay = DofLayout(WORLD, owner)
    full = np.arange(6, dtype=float) * 1.5
    v = lay.vec(full)
    assert np.array_equal(lay.gather(v), full)
    v.destroy()
    ijk = np.stack(np.meshgrid(np.arange(3), np.arange(10), np.arange(2), indexing="ij"), -1).reshape(-1, 3)
    part = grid_slabs(ijk, 2)
    assert np.bincount(part).tolist() == [30, 30]
    # cut across the long direction (j): one slab holds j < 5, the other j >= 5
    assert set(ijk[part == 0, 1]) == set(range(5)) and set(ijk[part == 1, 1]) == set(range(5, 10))


def test_a_model_that_differs_between_ranks_is_refused_on_every_rank() -> None:
    """A rank-dependent input gives the same error on every rank instead of a hang."""
    case = bar_scene("L9", dx=1.0 if WORLD.rank == 0 else 2.0)
    model = build(case.scene, WORLD)
    with pytest.raises(InputError, match="differs between the MPI ranks"):
        model.solve(route="kkt")


def test_options_that_differ_between_ranks_are_refused_on_every_rank() -> None:
    model = build(bar_scene("L9").scene, WORLD)
    bad = {"ksp_type": "cg", "pc_type": "gamg"} if WORLD.rank == 0 else {"ksp_type": "cgg"}
    with pytest.raises(InputError, match="differs between the MPI ranks"):
        model.solve(route="condensed", petsc_options=bad)


def test_bad_input_on_every_rank_is_the_usual_error() -> None:
    model = build(bar_scene("L9").scene, WORLD)
    with pytest.raises(InputError, match="route="):
        model.solve(route="no-such-route")
    with pytest.raises(InputError, match="multigrid options"):
        from dolfinx_pdcuf.coupling.routes import solve_condensed_gmg

        solve_condensed_gmg(model.hybrid, multigrid={"levels": 3})


def test_smoothers_beyond_products_and_the_diagonal_name_the_storage_that_has_them() -> None:
    """On N ranks the smoothed levels of condensed-gmg are operators of products and the diagonal; SOR there is
    refused on every rank with the fix, which works.
    """
    from dolfinx_pdcuf.errors import ConvergenceError

    model = build(bar_scene("L9").scene, WORLD)
    sor = {"mg_levels_pc_type": "sor"}
    with pytest.raises(ConvergenceError, match="storage='aij'"):
        model.solve(route="condensed-gmg", petsc_options=sor)
    from dolfinx_pdcuf.coupling.routes import solve_condensed_gmg

    sol = solve_condensed_gmg(model.hybrid, sor, storage="aij")
    ref = model.solve(route="condensed-gmg")
    assert _rel(sol.U, ref.hybrid.U) <= 1e-8


def test_output_is_written_once_and_equals_serial(tmp_path: Path) -> None:
    """write_scene on two ranks writes the serial files (the particle data identical), once."""
    import h5py  # noqa: F401  (shipped with the dolfinx wheel's dependencies? skip if not)

    from dolfinx_pdcuf.io.xdmf import write_scene

    folder = Path(WORLD.bcast(str(tmp_path) if WORLD.rank == 0 else None))
    case = bar_scene("L9")
    sol = build(case.scene, WORLD).solve(route="kkt")
    ref = build(case.scene, MPI.COMM_SELF).solve(route="kkt")
    par = write_scene(sol, folder / "par", comm=WORLD)
    WORLD.barrier()
    if WORLD.rank == 0:
        ser = write_scene(ref, folder / "ser", comm=MPI.COMM_SELF)
        names = sorted(p.name for p in (folder / "par").iterdir())
        assert names == sorted(p.name for p in (folder / "ser").iterdir())
        assert len(par) == len(ser)
        import h5py as h5

        for name in names:
            if name.startswith("particles") and name.endswith(".h5"):
                with h5.File(folder / "par" / name) as a, h5.File(folder / "ser" / name) as b:
                    keys: list[str] = []
                    a.visit(lambda k: keys.append(k) if isinstance(a[k], h5.Dataset) else None)
                    assert keys
                    for k in keys:
                        assert _rel(np.asarray(a[k], dtype=float), np.asarray(b[k], dtype=float)) <= 1e-10, k
    WORLD.barrier()


def test_demo_runs_under_mpiexec(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The S1 demo (quick) on two ranks: it runs to the end and writes its results once."""
    folder = WORLD.bcast(str(tmp_path / "demo") if WORLD.rank == 0 else None)
    monkeypatch.setattr(sys, "argv", ["demo_bar_tension.py", folder, "--quick"])
    monkeypatch.setenv("MPLBACKEND", "Agg")
    runpy.run_path(str(ROOT / "demos" / "demo_bar_tension.py"), run_name="__main__")
    WORLD.barrier()
    assert os.path.exists(os.path.join(folder, "results.json"))


def test_command_line_under_mpiexec(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``mpiexec -n 2 python -m dolfinx_pdcuf bar``: the distributed solve, rank 0 reports and writes."""
    from dolfinx_pdcuf.cli import _scene_kwargs, build_parser, main
    from dolfinx_pdcuf.scene.builtin import SCENES

    folder = Path(WORLD.bcast(str(tmp_path / "cli") if WORLD.rank == 0 else None))
    assert main(["bar", "--output", str(folder)]) == 0
    out = capsys.readouterr().out
    WORLD.barrier()
    if WORLD.rank == 0:
        assert "u_y(tip)" in out and (folder / "results.json").exists()
        import json

        rec = json.loads((folder / "results.json").read_text())
        case = SCENES["bar"](**_scene_kwargs(build_parser().parse_args(["bar"])))
        ref = build(case.scene, MPI.COMM_SELF).solve()
        tip = float(ref.fe.displacement([[0.0, 100.0, 0.0]])[0, 1])
        assert rec["quantities"]["u_y(tip)"] == pytest.approx(tip, rel=1e-10)
    else:
        assert out == ""


def _dcb_model(comm: MPI.Comm):
    """A small double cantilever beam (the specimen of demos/demo_dcb.py, shorter and at dx = 1: 1,188 PD
    dofs): the coupled model with the pre-crack cut, the mask of the bonds across the mid-plane, the
    critical stretch and the load-line opening (the control).
    """
    from dolfinx_pdcuf.coupling.growth import with_blocks
    from dolfinx_pdcuf.cuf.loads import Clamp, PointForce
    from dolfinx_pdcuf.cuf.section import CrossSection
    from dolfinx_pdcuf.cuf.shapes import Rect
    from dolfinx_pdcuf.materials import IsotropicMaterial
    from dolfinx_pdcuf.peridynamics.cracks import PlanarCrack, cut_bonds
    from dolfinx_pdcuf.peridynamics.fracture import critical_stretch, with_neighbours
    from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene

    b, h, y1, y2 = 3.0, 3.0, 8.0, 24.0
    mat = IsotropicMaterial(1.0e4, 0.25)
    arm = [CrossSection.rectangle(b, h, mat, element="L9", n=(1, 2), center=(b / 2, z), name="arm")
           for z in (h / 2, -h / 2)]
    body = CrossSection.rectangle(b, 2 * h, mat, element="L9", n=(1, 4), center=(b / 2, 0.0),
                                  footprints={"dcb": Rect(0, b, -h, h)}, name="body")
    scene = Scene(beams=(BeamPart("arm_up", arm[0], "L9", (0.0, 4.0, y1)),
                         BeamPart("arm_lo", arm[1], "L9", (0.0, 4.0, y1)),
                         BeamPart("body", body, "L9", (y1, y2, 32.0, 40.0))),
                  zones=(PDPart("dcb", (0.0, y1, -h), (b, y2, h), dx=1.0, E=1.0e4, m=3.0, layout="cell",
                                surface_correction="volume"),),
                  supports=(Clamp(40.0, beam="body"),),
                  loads=(PointForce((b / 2, 0.0, h / 2), (0.0, 0.0, 1.0)),
                         PointForce((b / 2, 0.0, -h / 2), (0.0, 0.0, -1.0))))
    hybrid = build(scene, comm).hybrid
    blk = hybrid.blocks[0]
    intact = blk.neighbours
    precrack = PlanarCrack(((-1.0, -1.0, 0.0), (b + 1.0, -1.0, 0.0), (b + 1.0, 12.0, 0.0), (-1.0, 12.0, 0.0)))
    model = with_blocks(hybrid, [with_neighbours(blk, intact.without_bonds(cut_bonds(blk.x, intact, blk.dx,
                                                                                      (precrack,))))])
    z = blk.x[:, 2]
    across = intact.bond_mask & ((z[:, None] > 0) != (z[np.maximum(intact.table, 0)] > 0))

    def opening(sol) -> float:
        fe = sol.beam_solution()
        u = [(fe.model.beam(name).point_operator(np.array([[b / 2, 0.0, zc]])) @ fe.beam_dofs(fe.model.beam(name)))
             .reshape(3)[2] for name, zc in (("arm_up", h / 2), ("arm_lo", -h / 2))]
        return float(u[0] - u[1])

    return model, across, critical_stretch(0.1, 1.0e4, blk.delta, 0.25), opening


@pytest.mark.parametrize(("route", "reuse"), [("kkt", "none"), ("condensed", "pc"), ("condensed-gmg", "pc"),
                                              ("condensed-gmg", "none")])
def test_crack_growth_matches_serial(route: str, reuse: str) -> None:
    """Crack growth on N ranks: the same bonds break in the same steps as on one rank, and the load
    factors and the final displacements agree (measured: at most 6e-12 U and 9e-13 in the load factors
    on 2 ranks; the kept preconditioners' CG stops at 1e-12).
    """
    from dolfinx_pdcuf.coupling.growth import grow

    runs = {}
    for name, comm in (("serial", MPI.COMM_SELF), ("world", WORLD)):
        model, across, s0, opening = _dcb_model(comm)
        runs[name] = grow(model, s0, [0.23, 0.27, 0.31], control=opening, route=route, reuse=reuse,
                          breakable=[across])
    a, b = runs["serial"], runs["world"]
    assert a.stopped == b.stopped == "done"
    assert [s.broken for s in b.steps] == [s.broken for s in a.steps] and a.steps[-1].broken_total > 0
    assert len(b.solves) == len(a.solves)
    assert np.array_equal(b.model.blocks[0].neighbours.table, a.model.blocks[0].neighbours.table)
    lam = np.array([s.load_factor for s in a.steps])
    assert np.abs(np.array([s.load_factor for s in b.steps]) - lam).max() <= 1e-10 * lam.max()
    assert _rel(b.solution.U, a.solution.U) <= 1e-10
    assert WORLD.allreduce(float(np.abs(b.solution.U - WORLD.bcast(b.solution.U)).max()), op=MPI.MAX) == 0.0


def test_crack_growth_arguments_that_differ_between_ranks_are_refused_on_every_rank() -> None:
    from dolfinx_pdcuf.coupling.growth import grow

    model, across, s0, opening = _dcb_model(WORLD)
    with pytest.raises(InputError, match="the input of grow differs between the MPI ranks"):
        grow(model, s0, [0.23, 0.27 + 0.01 * WORLD.rank], control=opening, breakable=[across])
