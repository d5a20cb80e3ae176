"""The linearised bias of the geometry from each uncalibrated global parameter.

At the solution, one full run with a global parameter one prior std above the case's value
gives its whitened residual column ``dr`` (per unit prior std); with the whitened Jacobian
``J`` of the free parameters and nuisances there and their prior scale ``s``, the estimate
moves by

    b = -(J^T J + diag(1/s^2))^-1 J^T dr

when the case's value lies one prior std above the record's (the nuisances move with it). One
column per global parameter, ``1 + k`` full runs for ``k`` parameters (the run at the solution
itself, then one per parameter); the geometry rows are kept (m per prior std).

:class:`PaddedEvaluator` lets the optimiser's vectors (geometry, calibrated values) through to
a forward whose vectors also hold the uncalibrated global parameters (at zero deviation).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from inverse.evaluator import EvalRequest, Evaluator, ForwardResult
from inverse.gn.state import nuisance_prior
from inverse.posterior import laplace_covariance

__all__ = ["PaddedEvaluator", "linearised_bias"]


class PaddedEvaluator:
    """An evaluator of the optimiser's vectors: appends ``n_pad`` zeros to ``theta`` and the
    incumbent (the uncalibrated global parameters at the case's values)."""

    def __init__(self, evaluator: Evaluator, n_pad: int):
        self._ev = evaluator
        self.n_pad = int(n_pad)

    @property
    def n_workers(self) -> int:
        return self._ev.n_workers

    def __getattr__(self, name):  # counts and logs of the evaluator it wraps
        return getattr(self._ev, name)

    def pad(self, v: np.ndarray | None) -> np.ndarray | None:
        return None if v is None else np.concatenate([np.asarray(v, float), np.zeros(self.n_pad)])

    def map(self, requests: Sequence[EvalRequest]) -> list[ForwardResult]:
        if not self.n_pad:
            return self._ev.map(list(requests))
        full = [replace(r, theta=self.pad(r.theta), incumbent=self.pad(r.incumbent))
                for r in requests]  # fmt: skip
        return self._ev.map(full)


def linearised_bias(problem, evaluator: Evaluator, result, rel_std: Sequence[float]) -> np.ndarray:
    """(n_parameters, k) bias of the estimate per prior std of each of ``k`` global
    parameters that follow the optimiser's vector in ``evaluator``'s requests (m for the
    geometry, 1 for calibrated values; zero for parameters outside the solution's free set).

    problem : the :class:`inverse.gn.state.GNProblem`; result : its
    :class:`inverse.gn.results.GNResult` (estimate, nuisances, ``jacobian_w`` and ``free`` at
    the solution); rel_std : (k,) prior std of the relative deviation of each (1).
    """
    par, obs = problem.parameters, problem.observations
    k = len(rel_std)
    base = np.concatenate([np.asarray(result.theta, float), np.zeros(k)])
    dynamic = obs.dynamic
    reqs = [EvalRequest(base.copy(), static_only=not dynamic)]
    for j, rel in enumerate(rel_std):
        v = base.copy()
        v[len(par) + j] = float(rel)
        reqs.append(EvalRequest(v, static_only=not dynamic))
    runs = evaluator.map(reqs)
    q = np.asarray(result.nuisance, float)
    p0 = obs.predict(runs[0], q)
    dr = np.column_stack([obs.whiten(obs.predict(r, q) - p0) for r in runs[1:]])
    free = np.asarray(result.free, dtype=int)
    scale = np.concatenate([par.prior_std[free], nuisance_prior(obs)[1]])
    J = np.asarray(result.jacobian_w, float)
    cov = laplace_covariance(J, scale)
    shift = -cov @ (J.T @ dr)
    out = np.zeros((len(par), k))
    out[free] = shift[: free.size]
    return out
