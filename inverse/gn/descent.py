"""The trust-radius descent of a window: projected Levenberg-Marquardt steps on the free
variables, the damping following a trust radius (MINPACK's updates), and the Jacobian between
steps: fresh (one batch of finite-difference columns) or updated by Broyden's rank-one secant
update from the step just taken (one full run, already made)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from inverse.gn.state import State, WindowBase

__all__ = [
    "MAX_REJECTIONS",
    "UPDATE_MIN_GAIN",
    "Descent",
    "Linearisation",
    "broyden_update",
    "parabola_shrink",
]

# consecutive rejected trial steps before a descent stops ("no_decrease"): with the trust
# radius shrinking to the parabola's minimum (0.1-0.5 of the step) after each, 8 rejections
# shorten a step by at least 2^8
MAX_REJECTIONS = 8

# least gain ratio (actual / predicted decrease) of a step after which the Jacobian is updated
# rather than recomputed: a step the linear model predicted well (rho >= 0.75 also widens the
# trust radius)
UPDATE_MIN_GAIN = 0.75


def broyden_update(
    jacobian_w: np.ndarray, dz: np.ndarray, dr: np.ndarray, scale: np.ndarray
) -> np.ndarray:
    """Broyden's ("good") rank-one update of a whitened Jacobian after a step ``dz`` (in the
    variables' units) that changed the whitened residual by ``dr``: the least change of J, in
    the metric of the prior-scaled variables ``dz / scale``, with ``J_new dz = dr``."""
    w = np.asarray(dz, dtype=float) / np.asarray(scale, dtype=float) ** 2
    norm = float(dz @ w)
    if not norm > 0:
        return jacobian_w
    return jacobian_w + np.outer(dr - jacobian_w @ dz, w) / norm


@dataclass
class Linearisation:
    """A window's Jacobian at its current state and how it was obtained.

    jacobian_w : (n_data, n_free + n_nuisance) whitened Jacobian. updates : Broyden updates
    since the last fresh (finite-difference) Jacobian; 0 = fresh.
    """

    jacobian_w: np.ndarray
    updates: int = 0

    @property
    def fresh(self) -> bool:
        return self.updates == 0


def parabola_shrink(slope: float, phi0: float, phi1: float) -> float:
    """Length factor in [0.1, 0.5] of the next step after a poor one: the minimum of the
    parabola with value ``phi0`` and slope ``slope`` (< 0) at 0 and value ``phi1`` at 1."""
    if not np.isfinite(phi1):
        return 0.1
    curvature = phi1 - phi0 - slope
    if slope >= 0 or curvature <= 0:
        return 0.5
    return float(np.clip(-0.5 * slope / curvature, 0.1, 0.5))


class Descent(WindowBase):
    """Damped steps from a state: the step as a function of the damping, its length, the
    damping of a given length, and the trial loop that accepts or rejects by a full run."""

    def _steps(self, s: State, J: np.ndarray):
        """The projected LM step as a function of the damping ``lam``, for one state and
        Jacobian: ``at(lam) -> (dz, predicted decrease of Phi, slope)``, slope = dPhi/dalpha
        at alpha = 0 along ``dz`` (of the linear model; negative)."""
        z = self.z_of(s)
        A = np.vstack([J, np.diag(1.0 / self.scale)])
        b = np.concatenate([s.residual_w, (z - self.mean) / self.scale])
        g = A.T @ b
        H = A.T @ A
        tol = 1e-12 * (self.hi - self.lo)
        held = ((z <= self.lo + tol) & (g > 0)) | ((z >= self.hi - tol) & (g < 0))
        f = ~held

        def at(lam: float) -> tuple[np.ndarray, float, float]:
            dz = self._bounded_step(z, H, g, f, lam)
            Adz = A @ dz
            predicted = float(b @ b - np.sum((b + Adz) ** 2))
            return dz, predicted, float(2.0 * b @ Adz)

        return at

    def _bounded_step(self, z, H, g, free, lam: float) -> np.ndarray:
        """The damped step of the variables ``free`` that stays inside the bounds: solved, cut
        to ``GNConfig.max_step``, and every variable it would carry past a bound fixed at that
        bound and the others solved again with it (an active set, grown until no step crosses;
        at most one pass per variable). Clipping the first solution instead can turn a descent
        step into one whose linear model predicts an increase of Phi."""
        d = np.diag(H)
        dz = np.zeros_like(z)
        at_bound = np.zeros_like(free)
        for _ in range(int(free.sum()) + 1):
            f = free & ~at_bound
            if f.any():
                rhs = -(g[f] + H[np.ix_(f, at_bound)] @ dz[at_bound])
                dz[f] = np.linalg.solve(H[np.ix_(f, f)] + lam * np.diag(d[f]), rhs)
            if self.cfg.max_step is not None:
                longest = np.max(np.abs(dz[f]) / self.scale[f]) if f.any() else 0.0
                if longest > self.cfg.max_step:
                    dz[f] *= self.cfg.max_step / longest
            crossing = f & ((z + dz < self.lo) | (z + dz > self.hi))
            if not crossing.any():
                break
            dz[crossing] = np.clip(z + dz, self.lo, self.hi)[crossing] - z[crossing]
            at_bound |= crossing
        return np.clip(z + dz, self.lo, self.hi) - z

    def length(self, dz: np.ndarray) -> float:
        """Step length in prior-std units (2-norm)."""
        return float(np.linalg.norm(dz / self.scale))

    def damping_for_length(self, steps, lam: float, target: float) -> float:
        """The damping whose step is ``target`` long (prior-std units): the trust radius of a
        Levenberg-Marquardt step, found by bisection in log(lambda) above ``lam``."""
        lo = max(lam, 1e-9)
        hi = lo
        for _ in range(60):
            hi *= 10.0
            if self.length(steps(hi)[0]) <= target:
                break
        for _ in range(40):
            mid = np.sqrt(lo * hi)
            if self.length(steps(mid)[0]) > target:
                lo = mid
            else:
                hi = mid
            if hi / lo < 1.05:
                break
        return hi

    def enough(self, s: State) -> float:
        """Smallest decrease of Phi worth another step at ``s``."""
        return max(self.cfg.ftol * s.objective, self.cfg.chi2_tol)

    def fresh_jacobian(self, s: State, stats: dict) -> Linearisation:
        """The finite-difference Jacobian at ``s`` (one batch of columns)."""
        stats["iterations"] += 1
        return Linearisation(self.jacobian(s))

    def after_step(
        self, s: State, t: State, lin: Linearisation, rho: float, stats: dict
    ) -> Linearisation:
        """The Jacobian at ``t`` after the accepted step ``s -> t`` with gain ratio ``rho``:
        Broyden-updated from ``lin`` while ``rho >= UPDATE_MIN_GAIN`` and fewer than
        ``GNConfig.jacobian_updates`` updates followed the last fresh one; else fresh. The
        nuisance columns are analytic: recomputed at ``t``, not updated."""
        if not (lin.updates < self.cfg.jacobian_updates and rho >= UPDATE_MIN_GAIN):
            return self.fresh_jacobian(t, stats)
        stats["jacobian_updates"] = stats.get("jacobian_updates", 0) + 1
        J = broyden_update(
            lin.jacobian_w, self.z_of(t) - self.z_of(s), t.residual_w - s.residual_w, self.scale
        )
        obs = self.p.observations
        J[:, self.free.size :] = obs.whiten(obs.nuisance_jacobian(t.result, t.nuisance))
        return Linearisation(J, lin.updates + 1)

    def believed_trial(self, s: State, lin: Linearisation, lam: float, stats: dict):
        """:meth:`trial` from ``s`` with ``lin``: ``(state, lam, stalled, lin)``. A stall is only
        believed with a fresh Jacobian: an updated one gets one trial, and if that stalls the
        damping is kept and ``lin`` is None (take a fresh Jacobian and try again)."""
        t, lam_next, stalled = self.trial(s, lin.jacobian_w, lam, stats, 0 if lin.fresh else 1)
        if stalled and not lin.fresh:
            return s, lam, stalled, None
        return t, lam_next, stalled, lin

    def trial(self, s: State, J: np.ndarray, lam: float, stats: dict, rejections: int = 0):
        """Damped steps from ``s`` until one lowers Phi: ``(state, lam, stalled)``.

        ``stalled`` is None with an accepted state, else why no step was taken: ``"xtol"``
        (step too short), ``"ftol"`` (predicted decrease too small), ``"no_decrease"``
        (``rejections`` trial runs in a row did not lower Phi; 0 = :data:`MAX_REJECTIONS`).

        The damping follows a trust radius, as MINPACK's ``lmder`` does (Moré 1978): after a
        step whose gain ratio rho (actual / predicted decrease) is at least 0.75 the radius
        doubles (lambda halves); between 0.25 and 0.75 it is kept; below 0.25, and after a
        rejected step, the next step is as long as the minimum of the parabola through Phi at
        0 (value and slope) and at the trial, between 0.1 and 0.5 of the step's length. The
        fixed growth of lambda after a rejection (x2, then x4, ...) took two rejections on
        average to reach a step the forward accepts.
        """
        steps = self._steps(s, J)
        for _ in range(rejections or MAX_REJECTIONS):
            dz, predicted, slope = steps(lam)
            if self.length(dz) < self.cfg.xtol:
                return s, lam, "xtol"
            if predicted < self.enough(s):
                return s, lam, "ftol"
            th, q = self.split(s, self.z_of(s) + dz)
            if np.array_equal(th, s.theta):  # only nuisances moved: no simulation needed
                t = State(self.p, th, q, s.result)
            else:
                (t,) = self.full_runs([th], [q])
            rho = (s.objective - t.objective) / predicted
            stats["history"].append(
                {"objective": s.objective, "trial": t.objective, "lambda": lam, "rho": rho}
            )
            accepted = rho > 1e-4 and np.isfinite(t.objective)
            if accepted and rho >= 0.75:
                lam_next = 0.5 * lam
            elif accepted and rho >= 0.25:
                lam_next = lam
            else:
                shrink = parabola_shrink(slope, s.objective, t.objective)
                lam_next = self.damping_for_length(steps, lam, shrink * self.length(dz))
            if accepted:
                stats["accepted"] += 1
                return t, lam_next, None
            stats["rejected"] += 1
            lam = lam_next
        return s, lam, "no_decrease"
