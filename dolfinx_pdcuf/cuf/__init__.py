"""Refined 1D beam finite elements of the Carrera Unified Formulation (CUF).

Stage by stage: plane shapes and section meshing (:mod:`.shapes`, :mod:`.section`),
quadrature on the section (:mod:`.quadrature`), cross-section expansions F_tau
(:mod:`.expansions`: Taylor TE-N, Lagrange L3-L16 and LP-p, hierarchical Legendre HL-p),
axial elements (:mod:`.axial`: B2-B4), the beam and its stiffness as a sum of Kronecker
products (:mod:`.beam`), supports and loads (:mod:`.loads`), variable kinematics along the
axis (:mod:`.joints`) and the pure-FE model with its solution (:mod:`.beam_model`).
:mod:`.extrusion` extrudes a section into a 3D mesh
(the solid reference and the beam output use it).
"""
