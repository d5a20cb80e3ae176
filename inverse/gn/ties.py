"""Tied parameters: a linear reparametrisation ``theta = base + T phi`` of a Gauss-Newton problem.

The pair-mean stage of Gauss-Newton fits, for every twin-wire pair ``(i, j)``, only the mean
``phi_k = (theta_i + theta_j) / 2`` and keeps the pair's half-difference where it is (``base``):
the force sees the pair mean well and the difference hardly at all, so the tied problem has
fewer, better-determined unknowns and fewer local minima. Unpaired parameters stay their own
column. :class:`TiedEvaluator` expands the reduced requests to full ones, so the forward and
the evaluator (serial or MPI) see ordinary parameter vectors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from inverse.evaluator import EvalRequest, Evaluator, ForwardResult
from inverse.gn.parameters import GNParameters

__all__ = ["PairTie", "TiedEvaluator", "pair_tie"]


@dataclass(frozen=True)
class PairTie:
    """``theta = base + T @ phi`` with each pair's two parameters on one column of ``T``.

    T : (n, m) 0/1 matrix (each row has one 1); base : (n,) m, zero mean within each column.
    reduced : the parameters ``phi`` (names ``<stem>.mean`` for pairs), prior N(mean of the
        column's prior means, prior_std / sqrt(count)) when the column's stds are equal (the
        prior of a mean of independent Gaussians; in general 1 / sqrt(sum 1/s^2)).
    """

    T: np.ndarray
    base: np.ndarray
    reduced: GNParameters

    def expand(self, phi: np.ndarray) -> np.ndarray:
        """Full parameters (m) of the reduced ``phi``."""
        return self.base + self.T @ np.asarray(phi, dtype=float)

    def project(self, theta: np.ndarray) -> np.ndarray:
        """The reduced parameters (column means, m) of a full ``theta``."""
        return (self.T.T @ np.asarray(theta, dtype=float)) / self.T.sum(axis=0)


def pair_tie(par: GNParameters, theta: np.ndarray) -> PairTie:
    """Tie each twin pair of ``par`` to its mean, keeping the half-differences of ``theta``."""
    n = len(par)
    theta = np.asarray(theta, dtype=float)
    column = -np.ones(n, dtype=int)
    groups: list[list[int]] = []
    for i, j in par.pairs:
        column[[i, j]] = len(groups)
        groups.append([i, j])
    for i in range(n):
        if column[i] < 0:
            column[i] = len(groups)
            groups.append([i])
    T = np.zeros((n, len(groups)))
    T[np.arange(n), column] = 1.0
    names, lo, hi, span, x, mu, sd = [], [], [], [], [], [], []
    for g in groups:
        stem = par.names[g[0]]
        names.append(stem.rsplit(".w", 1)[0] + ".mean" if len(g) > 1 else stem)
        lo.append(max(par.lower[g]))
        hi.append(min(par.upper[g]))
        span.append(par.span[g[0]])
        x.append(float(np.mean(par.x[g])))
        mu.append(float(np.mean(par.prior_mean[g])))
        sd.append(float(1.0 / np.sqrt(np.sum(1.0 / par.prior_std[g] ** 2))))
    reduced = GNParameters(
        tuple(names), np.array(lo), np.array(hi), np.array(span), np.array(x),
        prior_mean=np.array(mu), prior_std=np.array(sd),
        whole_record=np.array([bool(par.whole_record[g[0]]) for g in groups]),
        fd_step=np.array([float(np.min(par.fd_step[g])) for g in groups]),
    )  # fmt: skip
    means = (T.T @ theta) / T.sum(axis=0)
    base = theta - T @ means
    # keep every tied member inside its bounds: the mean's bounds shrink by the half-difference
    spread_lo = np.array([np.max(par.lower[g] - base[g]) for g in groups])
    spread_hi = np.array([np.min(par.upper[g] - base[g]) for g in groups])
    lower = np.maximum(reduced.lower, spread_lo)
    upper = np.maximum(np.minimum(reduced.upper, spread_hi), lower + 1e-9)
    reduced = replace(reduced, lower=lower, upper=upper)
    return PairTie(T, base, reduced)


class TiedEvaluator:
    """An evaluator of reduced requests: expands ``theta`` (and the incumbent) with ``tie``."""

    def __init__(self, evaluator: Evaluator, tie: PairTie):
        self._ev = evaluator
        self.tie = tie

    @property
    def n_workers(self) -> int:
        return self._ev.n_workers

    def map(self, requests: Sequence[EvalRequest]) -> list[ForwardResult]:
        full = [
            replace(
                r,
                theta=self.tie.expand(r.theta),
                incumbent=None if r.incumbent is None else self.tie.expand(r.incumbent),
            )
            for r in requests
        ]
        return self._ev.map(full)
