"""Loads and supports on PD particles: layers, body force, traction, prescribed displacement.

A peridynamic boundary condition acts on a volume layer of particles, not on a surface:
tractions become a body force on the surface layer (force per volume b = t / h on a layer of
thickness h), prescribed displacements are imposed on a layer (usually one horizon thick),
Madenci & Oterkus, Peridynamic Theory and Its Applications (2014), sec. 2.6 / 4.4.

Faces are named ``"x-", "x+", "y-", "y+", "z-", "z+"`` and lie on the bounding box of the
zone's region. Serial.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dolfinx_pdcuf.errors import InputError

FACES: tuple[str, ...] = ("x-", "x+", "y-", "y+", "z-", "z+")


def parse_face(face: str) -> tuple[int, int]:
    """Axis (0, 1, 2) and side (-1 or +1) of a face name like ``"y+"``."""
    if face not in FACES:
        raise InputError(f"face = {face!r}; expected one of {FACES}.")
    return "xyz".index(face[0]), (1 if face[1] == "+" else -1)


def face_layer(
    x: npt.NDArray[np.float64],
    lo: npt.NDArray[np.float64],
    hi: npt.NDArray[np.float64],
    face: str,
    thickness: float,
) -> npt.NDArray[np.int64]:
    """Indices of the particles within ``thickness`` of a face of the box [lo, hi].

    A particle at distance d from the face plane belongs to the layer if d < thickness (with
    a relative tolerance of 1e-9, so that a layer of thickness k dx holds exactly k particle
    layers in both grid layouts).

    Args:
        x: Particle coordinates (N, 3).
        lo: Lower corner of the zone's bounding box.
        hi: Upper corner.
        face: Face name.
        thickness: Layer thickness (> 0).

    Returns:
        Sorted particle indices.
    """
    axis, side = parse_face(face)
    if not np.isfinite(thickness) or thickness <= 0.0:
        raise InputError(f"face_layer: thickness = {thickness!r} must be a finite positive length.")
    plane = hi[axis] if side > 0 else lo[axis]
    d = np.abs(x[:, axis] - plane)
    return np.flatnonzero(d < thickness * (1.0 - 1e-9))


def dofs_of(particles: npt.ArrayLike, components: str | tuple[int, ...] = "xyz") -> npt.NDArray[np.int64]:
    """Interleaved dof indices 3 i + c of particles and components.

    Args:
        particles: Particle indices.
        components: ``"xyz"``, a subset like ``"x"``/``"yz"``, or a tuple of ints 0..2.

    Returns:
        Dof indices, grouped by particle.
    """
    comps = tuple("xyz".index(c) for c in components) if isinstance(components, str) else tuple(components)
    if not comps or any(c not in (0, 1, 2) for c in comps):
        raise InputError(f"dofs_of: components = {components!r}; expected a subset of 'xyz' or of (0, 1, 2).")
    p = np.asarray(particles, dtype=np.int64).reshape(-1)
    return (3 * p[:, None] + np.array(comps)[None, :]).reshape(-1)


def body_force_vector(
    n: int, volume: npt.NDArray[np.float64], b: npt.ArrayLike, particles: npt.ArrayLike | None = None
) -> npt.NDArray[np.float64]:
    """Nodal forces ``F_i = b V_i`` of a body force density b (force per volume).

    Args:
        n: Number of particles.
        volume: Particle volumes (N,).
        b: Body force density, a 3-vector or (len(particles), 3).
        particles: Particles loaded (default all).

    Returns:
        Interleaved force vector (3N,).
    """
    idx = np.arange(n) if particles is None else np.asarray(particles, dtype=np.int64).reshape(-1)
    bb = np.broadcast_to(np.asarray(b, dtype=np.float64), (idx.size, 3))
    if not np.all(np.isfinite(bb)):
        raise InputError(f"body force b = {b!r} contains NaN or infinite values.")
    F = np.zeros((n, 3))
    F[idx] += bb * volume[idx, None]
    return F.reshape(-1)


@dataclass(frozen=True)
class PrescribedDisplacement:
    """Displacement prescribed on a volume layer of particles.

    Attributes:
        dofs: Interleaved dof indices.
        values: Prescribed values, one per dof.
    """

    dofs: npt.NDArray[np.int64]
    values: npt.NDArray[np.float64]

    def __post_init__(self) -> None:
        d = np.asarray(self.dofs, dtype=np.int64).reshape(-1)
        v = np.broadcast_to(np.asarray(self.values, dtype=np.float64), d.shape).copy()
        if not np.all(np.isfinite(v)):
            raise InputError("PrescribedDisplacement: values contain NaN or infinite entries.")
        if np.unique(d).size != d.size:
            raise InputError("PrescribedDisplacement: a dof is prescribed twice; merge the layers first.")
        object.__setattr__(self, "dofs", d)
        object.__setattr__(self, "values", v)

    @staticmethod
    def merge(*parts: "PrescribedDisplacement") -> "PrescribedDisplacement":
        """Union of several prescriptions (the later one wins on a shared dof)."""
        d = np.concatenate([p.dofs for p in parts])
        v = np.concatenate([p.values for p in parts])
        rev_d, first = np.unique(d[::-1], return_index=True)
        return PrescribedDisplacement(rev_d, v[::-1][first])
