"""Gauss-Newton identification: all data in one weighted least-squares objective with a prior.

One module per concept: :mod:`~inverse.gn.config` (settings), :mod:`~inverse.gn.state` (a
window's variables and evaluations), :mod:`~inverse.gn.descent` (trust-radius descent),
:mod:`~inverse.gn.globalisation` (swap trial, multistart, polish), :mod:`~inverse.gn.posterior`,
:mod:`~inverse.gn.results`, :mod:`~inverse.gn.window` (one window, start to posterior) and
:mod:`~inverse.gn.run` (the steps of a whole run); the stages' pieces :mod:`~inverse.gn.ties`
(pair means), :mod:`~inverse.gn.continuation` (low-passed records), the parameters
(:mod:`~inverse.gn.parameters`) and the result file (:mod:`~inverse.gn.dataset`).
"""
