"""A window's variables and evaluations: the problem, an evaluated point, the full runs and the
finite-difference Jacobian columns (restarted before the parameter, truncated after it; a
parameter that acts on the whole record: a full run)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from inverse.evaluator import EvalRequest, ForwardResult
from inverse.gn.config import GNConfig
from inverse.gn.parameters import GNParameters
from inverse.replay import ReplayingEvaluator
from inverse.residuals import ObservationSet

__all__ = ["GNProblem", "State", "WindowBase", "fill_truncated", "nuisance_prior"]


@dataclass(frozen=True)
class GNProblem:
    """What is identified (parameters) from what (observations)."""

    parameters: GNParameters
    observations: ObservationSet


class State:
    """An evaluated point: parameters, nuisances, the full run there and its residual."""

    def __init__(self, problem: GNProblem, theta, nuisance, result: ForwardResult):
        obs = problem.observations
        par = problem.parameters
        self.theta = np.asarray(theta, dtype=float)
        self.nuisance = np.asarray(nuisance, dtype=float)
        self.result = result
        self.residual_w = obs.residual(result, self.nuisance)
        self.chi2 = float(self.residual_w @ self.residual_w)
        prior = (self.theta - par.prior_mean) / par.prior_std
        q = nuisance_prior(obs)
        nres = (self.nuisance - q[0]) / q[1]
        self.objective = self.chi2 + float(prior @ prior) + float(nres @ nres)


def nuisance_prior(obs: ObservationSet) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(initial, prior std, lower, upper) of the nuisances."""
    q = obs.nuisances
    return (
        np.array([n.initial for n in q], dtype=float),
        np.array([n.prior_std for n in q], dtype=float),
        np.array([n.lower for n in q], dtype=float),
        np.array([n.upper for n in q], dtype=float),
    )


def fill_truncated(res: ForwardResult, base: ForwardResult) -> ForwardResult:
    """``res`` with its NaN samples (after stop_x) taken from the incumbent's run ``base``."""

    def fill(a, b):
        a = np.asarray(a, dtype=float)
        if a.shape != np.shape(b):
            return a
        return np.where(np.isnan(a), b, a)

    obs = {k: fill(v, base.observables.get(k, v)) for k, v in res.observables.items()}
    return ForwardResult(fill(res.force, base.force), res.wall_time, res.info, obs)


class WindowBase:
    """The variables of one window (its free parameters, then the nuisances; their prior scale
    and bounds) and its evaluations."""

    def __init__(
        self, problem: GNProblem, evaluator: ReplayingEvaluator, config: GNConfig, free: np.ndarray
    ):
        self.p = problem
        self.ev = evaluator
        self.cfg = config
        self.free = np.asarray(free, dtype=int)
        self.static = not problem.observations.dynamic
        par = problem.parameters
        q0, qs, qlo, qhi = nuisance_prior(problem.observations)
        self.scale = np.concatenate([par.prior_std[self.free], qs])
        self.lo = np.concatenate([par.lower[self.free], qlo])
        self.hi = np.concatenate([par.upper[self.free], qhi])
        self.mean = np.concatenate([par.prior_mean[self.free], q0])

    # evaluations -------------------------------------------------------------------------
    def full_runs(self, thetas: list[np.ndarray], nuisances: list[np.ndarray]) -> list[State]:
        reqs = [EvalRequest(np.array(t, dtype=float), static_only=self.static) for t in thetas]
        results = self.ev.map(reqs)
        return [State(self.p, t, q, r) for t, q, r in zip(thetas, nuisances, results, strict=True)]

    def jacobian(self, s: State, free: np.ndarray | None = None) -> np.ndarray:
        """(n_data, n_free + n_nuisance) whitened Jacobian at ``s``."""
        free = self.free if free is None else free
        par, obs, cfg = self.p.parameters, self.p.observations, self.cfg
        reqs, steps = [], []
        for i in free:
            step = cfg.fd_step if np.isnan(par.fd_step[i]) else float(par.fd_step[i])
            h = step if s.theta[i] + step <= par.upper[i] else -step
            th = s.theta.copy()
            th[i] += h
            restart = stop = None
            if not self.static and not par.whole_record[i]:  # else a full run
                if cfg.column_margin is not None:
                    x_at = par.x[i]
                    if cfg.restart_per == "span":
                        x_at = par.x[par.span == par.span[i]].min()
                    restart = float(x_at - cfg.column_margin)
                if cfg.column_length is not None:
                    stop = float(par.x[i] + cfg.column_length)
            reqs.append(EvalRequest(th, restart, s.theta.copy(), stop, self.static, True))
            steps.append(h)
        results = self.ev.map(reqs) if reqs else []
        base = obs.predict(s.result, s.nuisance)
        cols = [
            (obs.predict(fill_truncated(r, s.result), s.nuisance) - base) / h
            for r, h in zip(results, steps, strict=True)
        ]
        jt = np.column_stack(cols) if cols else np.zeros((obs.n_data, 0))
        jn = obs.nuisance_jacobian(s.result, s.nuisance)
        return obs.whiten(np.hstack([jt, jn]))

    # the step ----------------------------------------------------------------------------
    def z_of(self, s: State) -> np.ndarray:
        return np.concatenate([s.theta[self.free], s.nuisance])

    def split(self, s: State, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = s.theta.copy()
        th[self.free] = z[: self.free.size]
        return th, z[self.free.size :].copy()
