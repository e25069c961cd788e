"""The coupled PD-CUF system: ties, the saddle-point system and the routes that solve it.

:mod:`.ties` finds the tied particles and builds the coupling matrix B;
:mod:`.hybrid` holds the coupled model (K = diag(K^PD, K^FE), F, B) and its solution;
:mod:`.routes` is the registry of solver routes (KKT direct, condensed direct, condensed
CG + GAMG, condensed CG + geometric multigrid); :mod:`.multigrid` builds the geometric
multigrid on the particle grids; :mod:`.growth` grows cracks in the PD zones under
incremental loading (bond failure, re-solves).
"""
