"""Fields of a solved PD block per particle: strain (least squares over the family) and the output set.

The strain of a particle is the least-squares fit of a uniform strain to the relative
displacements of its bonds (Gauss-weighted sums over the family), from which the stress
follows by the zone's elastic law; :func:`pd_particle_fields` gathers what the particle
XDMF writes (displacement, strain, stress, von Mises, tied flag).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.materials import voigt_to_tensor

if TYPE_CHECKING:

    pass


# --------------------------------------------------------------------- point clouds
def pd_strain(block, u: npt.ArrayLike, chunk: int = 1 << 14) -> npt.NDArray[np.float64]:
    r"""Per-particle small strain of a PD displacement, (N, 6) Voigt with engineering shears.

    The nonlocal deformation gradient of state-based PD (Silling et al., J. Elasticity 88
    (2007) 151-184, eq. 5.2): with bonds xi = x_j - x_i and eta = u_j - u_i over the
    horizon, weighted by the neighbour volumes,

    $$ \mathbf K_i = \sum_j V_j\, \boldsymbol\xi \otimes \boldsymbol\xi, \qquad
       \nabla\mathbf u_i \approx \Big(\sum_j V_j\, \boldsymbol\eta \otimes \boldsymbol\xi\Big)\mathbf K_i^{-1}, $$

    a least-squares fit, exact for affine displacements (also at surfaces), so a
    homogeneous strain is recovered at every particle; eps = sym(grad u).

    Args:
        block: a :class:`~dolfinx_pdcuf.peridynamics.PDBlock`.
        u: interleaved displacement (3N,) or (N, 3).
        chunk: particles per vectorised batch (bounds the (chunk, n_offsets, 3) temporaries).
    """
    U = np.asarray(u, dtype=float).reshape(-1, 3)
    x = block.x
    if U.shape[0] != x.shape[0]:
        raise InputError(f"pd_strain: u has {U.shape[0]} particles' values, the block has {x.shape[0]}.")
    nbrs = block.neighbours
    vol = block.volume
    out = np.empty((x.shape[0], 6))
    for s in range(0, x.shape[0], chunk):
        t = nbrs.rows(slice(s, s + chunk))
        valid = t >= 0
        j = np.where(valid, t, 0)
        w = np.where(valid, vol[j], 0.0)
        xi = x[j] - x[s:s + chunk, None, :]
        eta = U[j] - U[s:s + chunk, None, :]
        K = np.einsum("pk,pka,pkb->pab", w, xi, xi)
        G = np.einsum("pk,pka,pkb->pab", w, eta, xi)
        H = np.linalg.solve(K.transpose(0, 2, 1), G.transpose(0, 2, 1)).transpose(0, 2, 1)  # G K^-1
        out[s:s + chunk] = np.column_stack([H[:, 0, 0], H[:, 1, 1], H[:, 2, 2], H[:, 1, 2] + H[:, 2, 1],
                                            H[:, 0, 2] + H[:, 2, 0], H[:, 0, 1] + H[:, 1, 0]])
    return out


def pd_particle_fields(block, u: npt.ArrayLike, tied: npt.ArrayLike | None = None,
                       zone: int = 0) -> dict[str, npt.NDArray]:
    """The standard per-particle fields of a PD block for :func:`write_particles_xdmf`.

    Args:
        block: a :class:`~dolfinx_pdcuf.peridynamics.PDBlock`.
        u: its interleaved displacement (3N,).
        tied: indices of the tied (interface) particles, or an (N,) boolean mask.
        zone: zone id written for every particle.

    Returns:
        {"u" (N, 3), "energy_density" (N,) (:meth:`PDBlock.energy_density`), "strain"
        (N, 3, 3) (:func:`pd_strain`, tensorial shears), "zone" (N,), "tied" (N,)}, and for a
        state-based zone, whose material's assembly has ``dilatation(u)``, "dilatation" (N,):
        the nonlocal volume change theta_i (LPS: ``theta_i = 3/m_i sum_j w V_j |xi| e``, Silling
        et al. 2007; tr(eps) for a uniform strain in the bulk).
    """
    n = block.n_particles
    U = np.asarray(u, dtype=float).reshape(-1)
    if U.size != 3 * n:
        raise InputError(f"pd_particle_fields: u has {U.size} entries, expected 3 N = {3 * n}.")
    flag = np.zeros(n, dtype=bool)
    if tied is not None:
        t = np.asarray(tied)
        if t.dtype == bool:
            if t.shape != (n,):
                raise InputError(f"pd_particle_fields: tied mask has shape {t.shape}, expected ({n},).")
            flag = t.copy()
        else:
            flag[t.astype(np.int64)] = True
    out = {
        "u": U.reshape(n, 3),
        "energy_density": block.energy_density(U),
        "strain": voigt_to_tensor(pd_strain(block, U), engineering_shear=True),
        "zone": np.full(n, int(zone), dtype=np.int32),
        "tied": flag,
    }
    dilatation = getattr(getattr(block, "assembly", None), "dilatation", None)
    if callable(dilatation):
        out["dilatation"] = np.asarray(dilatation(U), dtype=np.float64).reshape(n)
    return out
