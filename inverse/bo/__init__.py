"""Bayesian-optimisation identification (the paper's method): small GP subproblems
(:mod:`~inverse.bo.optimiser`) in the schedules A1..A5 (:mod:`~inverse.bo.schedules`), run and
journaled by :mod:`~inverse.bo.identify`, written by :mod:`~inverse.bo.dataset`.
"""
