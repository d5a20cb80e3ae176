"""Inverse problem: catenary geometry from contact force and surveys (no PETSc, no Prefect).

Subpackages: :mod:`inverse.gn` (Gauss-Newton windows with their posterior) and :mod:`inverse.bo`
(the paper's Bayesian-optimisation schedules A1..A5); beside them the data side (records,
surveys, residual blocks), the evaluators and the journals both optimisers use.
"""
