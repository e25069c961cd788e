"""Studies on solved models: quantities, rows of model comparisons, sweeps, the demos' options.

:mod:`.measures` (quantities of interest: the S1 Poisson ratio, the interface kink),
:mod:`.rows` (one row engine and record schema for model comparisons), :mod:`.sweep`
(speed/accuracy sweeps with Pareto fronts), :mod:`.adapt` (adaptive kinematics along the beam: a
model that picks its own kinematics for a tolerance), :mod:`.demo` (the demos' command-line options).
"""
