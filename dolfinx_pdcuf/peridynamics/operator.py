"""Matrix-free application of K^PD from the grid stencil, and its PETSc shell Mat.

``(K u)_i = D_i u_i - sum_o G_io B_o m_{i+o} u_{i+o}`` with B_o the constant bond block of
offset o (:func:`.stiffness.stencil_blocks`), D_i the diagonal block and m the particle mask.

Two evaluation paths, both vectorised and storing no matrix:

- ``"fft"``: when the surface factor is separable, G_ij = (lambda_i + lambda_j)/2 (no
  correction: lambda = 1; volume method), the sum over offsets is a discrete convolution of
  the masked field on the grid with the (even) stencil kernel,
  ``sum_o B_o v_{i+o} = (B * v)_i``, done with real FFTs on a grid padded by the stencil
  radius (no wrap-around). Cost O(N log N), independent of the number of offsets.
- ``"gather"``: any surface factor (energy method): a loop over the stencil offsets (not
  over particles), each a vectorised gather from the neighbour table.

The convolution sums over every occupied grid position within the stencil, i.e. it assumes
the uncut lattice. A table with bonds removed (cracks, :mod:`.cracks`; broken bonds) is
detected (:func:`lattice_is_complete`): ``"auto"`` then takes the gather path and ``"fft"``
is refused.

Serial.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt
import scipy.fft as sfft
from mpi4py import MPI
from petsc4py import PETSc

from dolfinx_pdcuf.errors import InputError
from dolfinx_pdcuf.peridynamics.bonds import Neighbours, bond_entries, find_neighbours
from dolfinx_pdcuf.peridynamics.corrections import bond_factors
from dolfinx_pdcuf.peridynamics.material import PDOperator

_SYM = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def lattice_is_complete(ijk: npt.NDArray[np.int64], nbrs: Neighbours) -> bool:
    """Whether the table holds every bond of the grid stencil among the particles (no bond removed).

    True at once for a table found on the grid (:attr:`.bonds.Neighbours.complete`); else the
    valid entries are counted, block by block of rows, against those of the grid's own table
    (:func:`.bonds.find_neighbours`, its rows formed per block, not stored).
    """
    if nbrs.complete:
        return True
    grid = find_neighbours(np.asarray(ijk, dtype=np.int64), nbrs.offsets)
    chunk = 1 << 14
    for s in range(0, nbrs.n_particles, chunk):  # blocks of rows, vectorised inside
        rows = slice(s, s + chunk)
        if (grid.rows(rows) >= 0).sum() != (nbrs.rows(rows) >= 0).sum():
            return False
    return True


class StencilOperator:
    """Matrix-free K^PD (numpy), built from the stencil data of a PD block.

    Args:
        ijk: Particle grid indices (N, 3).
        nbrs: Neighbour table.
        blocks: Bond stiffness of every offset (n_off, 3, 3).
        diag: Diagonal blocks (N, 3, 3) of K^PD.
        surface_method: ``"none"``, ``"volume"`` or ``"energy"``.
        surface: Particle surface factors (see :func:`.corrections.surface_factors`).
        path: ``"auto"`` (FFT when separable, else gather), ``"fft"`` or ``"gather"``.
        complete: True if the caller knows the table holds every stencil bond (no bond removed),
            which skips the check :func:`lattice_is_complete` of the FFT path; None: check.
    """

    def __init__(
        self,
        ijk: npt.NDArray[np.int64],
        nbrs: Neighbours,
        blocks: npt.NDArray[np.float64],
        diag: npt.NDArray[np.float64],
        surface_method: str = "none",
        surface: npt.NDArray[np.float64] | None = None,
        path: str = "auto",
        complete: bool | None = None,
    ) -> None:
        if path not in ("auto", "fft", "gather"):
            raise InputError(f"StencilOperator: path = {path!r}; expected 'auto', 'fft' or 'gather'.")
        separable = surface_method in ("none", "volume")
        if path == "fft" and not separable:
            raise InputError(
                f"StencilOperator: the FFT path needs a separable surface factor, got {surface_method!r}; "
                "use path='gather' or 'auto'."
            )
        if path in ("auto", "fft") and separable and not (complete or lattice_is_complete(ijk, nbrs)):
            if path == "fft":
                raise InputError(
                    "StencilOperator: the FFT path convolves over the uncut lattice, but the neighbour table has "
                    "bonds removed (cracks or broken bonds); use path='gather' or 'auto'.")
            separable = False
        self.path = ("fft" if separable else "gather") if path == "auto" else path
        self.n = int(ijk.shape[0])
        self._nbrs, self._blocks, self._diag = nbrs, blocks, diag
        self._method, self._surface = surface_method, surface
        if self.path == "fft":
            self._setup_fft(ijk, nbrs.offsets, blocks)

    # -- FFT path -------------------------------------------------------------------------
    def _setup_fft(
        self, ijk: npt.NDArray[np.int64], offsets: npt.NDArray[np.int64], blocks: npt.NDArray[np.float64]
    ) -> None:
        r = int(np.abs(offsets).max())
        n_grid = ijk.max(axis=0) + 1
        self._shape = tuple(int(sfft.next_fast_len(int(s + r), real=True)) for s in n_grid)
        self._lin = np.ravel_multi_index(tuple(ijk.T), self._shape)
        kernel = np.zeros((6, *self._shape))
        idx = tuple((offsets % np.array(self._shape)).T)
        for c, (a, b) in enumerate(_SYM):  # six tensor components
            kernel[c][idx] = blocks[:, a, b]
        self._khat = sfft.rfftn(kernel, axes=(1, 2, 3), workers=-1)
        self._lam = None if self._method == "none" else np.asarray(self._surface, dtype=np.float64)

    def _convolve(self, v: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """sum_o B_o v_{i+o} at the particles, for a particle field v (N, 3)."""
        grid = np.zeros((3, int(np.prod(self._shape))))
        grid[:, self._lin] = v.T
        vhat = sfft.rfftn(grid.reshape(3, *self._shape), axes=(1, 2, 3), workers=-1)
        k = self._khat
        out_hat = np.empty_like(vhat)
        out_hat[0] = k[0] * vhat[0] + k[5] * vhat[1] + k[4] * vhat[2]
        out_hat[1] = k[5] * vhat[0] + k[1] * vhat[1] + k[3] * vhat[2]
        out_hat[2] = k[4] * vhat[0] + k[3] * vhat[1] + k[2] * vhat[2]
        out = sfft.irfftn(out_hat, s=self._shape, axes=(1, 2, 3), workers=-1).reshape(3, -1)
        return out[:, self._lin].T

    # -- gather path ----------------------------------------------------------------------
    def _gather_apply(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        nbrs = self._nbrs
        n_off = nbrs.n_offsets
        bmat = self._blocks.reshape(3 * n_off, 3)  # rows (k, b), columns a: B_kba = B_kab
        f = np.zeros_like(u)
        chunk = 1 << 15
        for s in range(0, self.n, chunk):  # chunks of rows; offsets vectorised per chunk
            rows = slice(s, min(s + chunk, self.n))
            tbl = nbrs.rows(rows)
            mask = bond_entries(tbl, nbrs.zero)
            G = bond_factors(self._method, self._surface, nbrs, rows)
            wgt = mask.astype(np.float64) if G is None else np.where(mask, G, 0.0)
            t = u[np.where(mask, tbl, 0)] * wgt[:, :, None]  # (rows, n_off, 3)
            f[rows] -= t.reshape(t.shape[0], 3 * n_off) @ bmat
        return f

    def apply(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """K^PD u for an interleaved dof vector u (3N,); returns (3N,)."""
        u3 = np.asarray(u, dtype=np.float64).reshape(self.n, 3)
        f = np.einsum("iab,ib->ia", self._diag, u3)
        if self.path == "gather":
            f += self._gather_apply(u3)
        elif self._lam is None:
            f -= self._convolve(u3)
        else:
            lam = self._lam[:, None]
            f -= 0.5 * (lam * self._convolve(u3) + self._convolve(lam * u3))
        return f.reshape(-1)

    def diagonal(self) -> npt.NDArray[np.float64]:
        """Diagonal entries of K^PD (3N,), for Jacobi preconditioning."""
        return np.einsum("iaa->ia", self._diag).reshape(-1).copy()


class _ShellContext:
    """petsc4py python-Mat context around a numpy apply function (serial)."""

    def __init__(self, apply: Callable[[np.ndarray], np.ndarray], diag: np.ndarray) -> None:
        self._apply, self._diag = apply, diag

    def mult(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:
        y.array[:] = self._apply(x.array_r)

    def multTranspose(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:
        self.mult(mat, x, y)  # K^PD is symmetric

    def getDiagonal(self, mat: PETSc.Mat, d: PETSc.Vec) -> None:
        d.array[:] = self._diag


def shell_mat(
    op: PDOperator,
    comm: MPI.Comm = MPI.COMM_SELF,
    petsc_options_prefix: str = "pd_shell_",
) -> PETSc.Mat:
    """PETSc shell (python) Mat applying K^PD matrix-free.

    Args:
        op: The matrix-free operator (a :class:`StencilOperator`, or any
            :class:`.material.PDOperator` of a material's own assembly).
        comm: Communicator; serial only (size 1).
        petsc_options_prefix: Options prefix of the Mat.

    Returns:
        The shell Mat (block size 3, symmetric); the caller owns it.
    """
    if comm.size != 1:
        raise InputError(f"shell_mat: communicator of size {comm.size}; the PD shell operator is serial.")
    n = 3 * op.n
    ctx = _ShellContext(op.apply, op.diagonal())
    M = PETSc.Mat().createPython(((n, n), (n, n)), context=ctx, comm=comm)
    M.setBlockSize(3)
    M.setOptionsPrefix(petsc_options_prefix)
    M.setOption(PETSc.Mat.Option.SYMMETRIC, True)
    M.setUp()
    return M
