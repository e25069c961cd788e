"""Adaptive kinematics along the beam (dolfinx_pdcuf.studies.adapt) and its command-line options.

Scenes of docs/scenes.md, made small: S1's bar (10 x 10 x 100, 100 N tension) and a short
S2 I-beam (500 mm, 5 B4 elements, section mesh 10, the corner load: bending + torsion), pure
FE unless said otherwise. About 15 s in all.
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx_pdcuf  # noqa: F401  (before petsc4py)
from dolfinx_pdcuf import cli
from dolfinx_pdcuf.cuf.loads import SurfaceTraction, Symmetry
from dolfinx_pdcuf.cuf.section import CrossSection
from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.materials import IsotropicMaterial
from dolfinx_pdcuf.scene.builder import build
from dolfinx_pdcuf.scene.builtin import SceneCase, bar_scene, ibeam_scene
from dolfinx_pdcuf.scene.types import BeamPart, Scene
from dolfinx_pdcuf.studies.adapt import adapt_kinematics, compact_layout, element_energies
from dolfinx_pdcuf.studies.rows import default_quantities

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="the adaptive loop builds serial models")

SHORT_IBEAM = functools.partial(ibeam_scene, with_pd=False, length=500.0, n_elements=5, le_mesh_size=10.0)


def _free_bar() -> SceneCase:
    """S1's bar in uniform tension without the clamp's lateral restraint: symmetry planes x = 0,
    z = 0 and y = 0. The exact field u = (-nu e x, e y, -nu e z), e = P / (E A), is linear in x
    and z, so TE1 holds it and TE2 adds nothing.
    """
    mat = IsotropicMaterial(1.0e4, 0.25)
    sec = CrossSection.rectangle(10.0, 10.0, mat, element="L4", n=(1, 1))
    scene = Scene((BeamPart("bar", sec, "TE1", (0.0, 25.0, 50.0, 75.0, 100.0), "B2"),), (),
                  (Symmetry("y", 0.0), Symmetry("x"), Symmetry("z")),
                  (SurfaceTraction(100.0, None, total_force=(0.0, 100.0, 0.0)),), name="S1")
    return SceneCase(scene, {"tip": (0.0, 100.0, 0.0)}, {})


def test_element_energies_sum_to_the_beam_energy():
    """sum_e 1/2 u_e^T K_e u_e = 1/2 u^T K u (K as Beam.stiffness assembles it) to round-off, for
    Taylor and Lagrange pieces, holed over PD zones (S2 with TE4 | L9 | TE4 at dx = 2).
    """
    case = ibeam_scene("L9", far_kinematics="TE4", dx=2.0, length=300.0, n_elements=5, le_mesh_size=10.0)
    model = build(case.scene)
    assert [b.kinematics for b in model.beams] == ["TE4", "L9", "TE4"]
    rng = np.random.default_rng(1)
    for b in model.beams:
        u = rng.standard_normal(b.num_dofs)
        e = element_energies(b, u)
        assert e.shape == (b.axial.num_elements,) and np.all(e > 0)
        assert math.isclose(e.sum(), 0.5 * u @ (b.stiffness() @ u), rel_tol=1e-12)


def test_estimate_is_zero_when_the_next_step_adds_nothing():
    """Uniform tension of the free bar: TE1 is exact (closed form u_y(tip) = P L / (E A) = 0.01), so
    the TE2 model is the same field: estimate and indicators vanish to round-off.
    """
    res = adapt_kinematics(_free_bar(), 0.01, ladder=("TE1", "TE2"))
    assert res.converged and len(res.steps) == 1 and "converged" in res.reason
    s = res.final
    assert math.isclose(s.quantities["u_y(tip)"], 100.0 * 100.0 / (1.0e4 * 100.0), rel_tol=1e-12)
    assert s.estimate < 1e-12
    energy = 0.5 * 100.0 * s.quantities["u_y(tip)"]
    assert max(s.indicators[0]) < 1e-20 * energy and set(s.indicator_kind[0]) == {"difference"}
    res_w = adapt_kinematics(_free_bar(), 0.01, quantities=["energy"], ladder=("TE1", "TE2"))
    assert math.isclose(res_w.final.quantities["energy"], energy, rel_tol=1e-12) and res_w.final.estimate < 1e-12


def test_true_error_decreases_monotonically_bending_and_torsion():
    """Short S2 I-beam under the corner load (bending + torsion), ladder TE2 -> TE4 -> TE8, against
    the uniform TE8 model (the top of the ladder): the error of every iterate is below the one
    before, the estimate |q_enr - q| / |q_enr| is within the true error's order, and the loop ends
    within the tolerance or at the ladder's end, saying which.
    """
    ref_case = SHORT_IBEAM("TE8")
    ref = default_quantities(ref_case, build(ref_case.scene).solve())
    res = adapt_kinematics(SHORT_IBEAM, 0.002, ladder=("TE2", "TE4", "TE8"), reference=ref)
    errs = [s.true_error for s in res.steps]
    assert len(errs) >= 3 and errs[0] > 0.05  # TE2 misses the torsion at B by far
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert [s.fe_dofs for s in res.steps] == sorted(s.fe_dofs for s in res.steps)
    for s in res.steps:
        if s.estimate is not None:
            assert 0.2 * s.true_error < s.estimate <= s.true_error * 1.0001  # one step ahead: a lower bound here
    assert res.converged == (res.final.estimate is not None and res.final.estimate <= 0.002)
    assert ("converged" in res.reason) if res.converged else ("ladder ends" in res.reason)
    assert res.final.kinematics.startswith("TE") and res.final.marked == ()
    txt = res.table()
    assert "estimate %" in txt and "true error %" in txt and res.reason in txt


def test_ladder_end_is_reported(tmp_path):
    """A one-step ladder cannot estimate: the result says that the ladder ends, not converged; JSON."""
    res = adapt_kinematics(SHORT_IBEAM, 0.01, ladder=("TE2",))
    assert not res.converged and "ladder ends" in res.reason and res.final.estimate is None
    doc = json.loads(res.to_json(tmp_path / "a" / "adapt.json").read_text())
    assert doc["converged"] is False and doc["steps"][0]["kinematics"] == "TE2[0-500]"
    assert compact_layout([((0.0, 300.0, "TE2"), (300.0, 700.0, "L9"))]) == "TE2[0-300] L9[300-700]"


def test_pd_zones_keep_their_lagrange_kinematics():
    """S1 coupled (dx = 2, m = 2, two B2 per 40 mm piece): the elements over the zone 40 <= y <= 60
    and one beyond each face keep L9 (the ladder's Lagrange step), only [0, 20] and [80, 100] adapt.
    """
    case = bar_scene("L9", m=2.0, dx=2.0, n_elements=2)
    res = adapt_kinematics(case, 0.05, ladder=("TE1", "L9"))
    assert res.steps[0].kinematics == "TE1[0-20] L9[20-80] TE1[80-100]"
    assert set(res.steps[0].indicator_kind[0][1:4]) == {"fixed"}
    assert res.steps[0].pd_dofs > 0 and res.converged


@pytest.mark.parametrize("kwargs, message", [
    (dict(tolerance=0.0), "tolerance=0.0"),
    (dict(tolerance=1.0), "0 < tol < 1"),
    (dict(tolerance=float("nan")), "tolerance=nan"),
    (dict(quantities=["-u_z(Q)"]), "-u_z(Q)"),
    (dict(ladder=("TE2", "XX9")), "unknown kinematics 'XX9'"),
    (dict(ladder=("TE2", "L16")), "needs a section meshed with L16"),
    (dict(ladder=()), "non-empty list"),
    (dict(theta=0.0), "theta=0.0"),
])
def test_bad_input(kwargs, message):
    """Bad input raises InputError at entry, naming what was given (nothing is solved)."""
    args = dict(tolerance=0.01)
    args.update(kwargs)
    tol = args.pop("tolerance")
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        adapt_kinematics(SHORT_IBEAM("L9"), tol, **args)


def test_cli_tolerance(capsys, tmp_path):
    """``bar --no-pd --tolerance 0.01 --ladder TE1,TE2`` prints the history; ``tradeoff ... --tolerance``
    adds the adaptive row (its kinematics column is the chosen layout); bad values exit with 2.
    """
    assert cli.main(["bar", "--no-pd", "--tolerance", "0.01", "--ladder", "TE1,TE2", "--output", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "estimate %" in out and "TE1[0-100]" in out and "tolerance 1 %" in out
    assert json.loads((tmp_path / "adapt.json").read_text())["ladder"] == ["TE1", "TE2"]
    assert cli.main(["tradeoff", "bar", "--grid", "kinematics=TE1,TE2", "--grid", "with_pd=false",
                     "--tolerance", "0.01", "--ladder", "TE1,TE2"]) == 0
    out = capsys.readouterr().out
    assert out.count("TE1[0-100]") == 1 and "TE2" in out
    for argv in (["bar", "--tolerance", "1.5"], ["bar", "--kinematics", "TE1", "--tolerance", "0.01"],
                 ["bar", "--no-pd", "--tolerance", "0.01", "--ladder", "TE1,YY2"]):
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        assert e.value.code == 2
    err = capsys.readouterr().err
    assert "(0, 1)" in err and "--ladder" in err and "YY2" in err


def test_sweep_adaptive_row():
    """sweep(..., tolerances=[0.01]) adds one adaptive row per combination of the other knobs, with
    the chosen layout as its kinematics and errors against the reference like every row; a
    tolerance outside (0, 1) is refused before anything is solved.
    """
    from dolfinx_pdcuf.studies.sweep import sweep

    res = sweep(lambda **kw: _free_bar(), {"kinematics": ["TE1"]}, tolerances=[0.01], ladder=("TE1", "TE2"))
    assert len(res.records) == 2
    row = res.records[1]
    assert row["status"] == "ok" and row["knobs"]["kinematics"] == "TE1[0-100]" and row["failure"] is None
    assert abs(row["errors"]["u_y(tip)"]) < 1e-12 and row["route"] == "adaptive"
    with pytest.raises(InputError, match="tolerances"):
        sweep(lambda **kw: _free_bar(), {"kinematics": ["TE1"]}, tolerances=[1.5])
