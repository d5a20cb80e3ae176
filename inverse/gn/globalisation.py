"""What a window does when its descent stalls: the twin-wire swap trial, the multistart from
swap candidates while the data are misfit, and the polish along the weakest directions."""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2 as chi2_dist

from inverse.gn.descent import Descent
from inverse.gn.state import State
from inverse.posterior import laplace_covariance

__all__ = ["SWAP_MIN_DIFFERENCE", "Globalisation"]

# m: twin pairs whose wires differ by less are not swapped (exchanging them changes nothing)
SWAP_MIN_DIFFERENCE = 1e-4


class Globalisation(Descent):
    """Swap trials, multistarts and the polish of one window (full runs checked)."""

    def swap_trial(
        self, s: State, J: np.ndarray | None = None
    ) -> tuple[State | None, int, list[State]]:
        """Best state among the twin-wire swaps (None if none lowers Phi), trials made, and
        every candidate, the mirror image first, then the most promising first (the starts of
        :meth:`multistart`).

        Promising: with the Jacobian ``J`` at ``s``, the lowest Phi predicted after one
        Levenberg-Marquardt step from the candidate, with the swapped pairs' columns of ``J``
        exchanged (the wires are alike: a swapped state's Jacobian is nearly the incumbent's,
        relabelled); without ``J``, the lowest Phi of the candidate itself. A swap that is right
        only once its neighbours are refitted raises Phi unrefitted: on ca220-small seed 6
        (positions 1-4 exchanged) the right block was start 6 by Phi, start 3 by the
        prediction (``benchmarks/gn_swap_rank.py``).

        Candidates: every run of up to ``swap_block_length`` consecutive free pairs (ordered
        by x) exchanged together, and all pairs exchanged (the mirror image). The force sees
        mostly the lower wire of a pair, so which wire is which can be wrong over a stretch of
        several positions; exchanging one pair of such a stretch alone does not lower Phi,
        exchanging the stretch does.
        """
        in_window = set(self.free.tolist())
        par = self.p.parameters
        pairs = sorted(
            ((i, j) for i, j in par.pairs if i in in_window and j in in_window),
            key=lambda p: par.x[p[0]],
        )
        differ = [abs(s.theta[i] - s.theta[j]) > SWAP_MIN_DIFFERENCE for i, j in pairs]
        blocks = [
            tuple(range(a, b))
            for a in range(len(pairs))
            for b in range(a + 1, min(len(pairs), a + self.cfg.swap_block_length) + 1)
            if any(differ[a:b])
        ]
        everything = tuple(range(len(pairs)))
        if any(differ) and everything not in blocks:  # the mirror image: always a candidate
            blocks.append(everything)
        if not blocks:
            return None, 0, []

        def swapped(ks) -> np.ndarray:
            th = s.theta.copy()
            for k in ks:
                i, j = pairs[k]
                th[i], th[j] = s.theta[j], s.theta[i]
            return th

        states = self.full_runs([swapped(b) for b in blocks], [s.nuisance] * len(blocks))
        n = len(states)
        # the starts of a multistart: the mirror image (all pairs exchanged; the force hardly
        # tells it from the right labelling once both are refitted), then the most promising
        mirror = [t for b, t in zip(blocks, states, strict=True) if b == everything]
        col = {int(f): c for c, f in enumerate(self.free)}

        def promise(b, t: State) -> float:
            if J is None:
                return t.objective
            Jb = J.copy()
            for k in b:
                ci, cj = col[pairs[k][0]], col[pairs[k][1]]
                Jb[:, [ci, cj]] = J[:, [cj, ci]]
            return t.objective - self._steps(t, Jb)(self.cfg.lambda0)[1]

        ranked = mirror + [
            t
            for _, _, t in sorted(
                (promise(b, t), k, t)
                for k, (b, t) in enumerate(zip(blocks, states, strict=True))
                if b != everything
            )
        ]
        order = sorted(
            (k for k, t in enumerate(states) if t.objective < self.kept_below(s)),
            key=lambda k: states[k].objective,
        )
        if not order:
            return None, n, ranked
        best = states[order[0]]
        union, used = [], set()
        for k in order:  # the improving blocks that do not overlap, best first
            if used.isdisjoint(blocks[k]):
                union.append(k)
                used.update(blocks[k])
        if len(union) > 1:
            (u,) = self.full_runs([swapped(sorted(used))], [s.nuisance])
            n += 1
            if u.objective < best.objective:
                best = u
        return best, n, ranked

    def multistart(self, s: State, starts: list[State], stats: dict, lam0: float) -> State | None:
        """Short descents (``multistart_iterations`` steps, no swaps, damping from ``lam0``)
        from each of ``starts``; the best end point if it lowers Phi below ``s``'s, else None."""
        best = None
        for t in starts:
            stats["multistarts"] += 1
            lin = self.fresh_jacobian(t, stats)
            lam = lam0
            steps = 0
            while steps < self.cfg.multistart_iterations:
                u, lam, stalled, lin = self.believed_trial(t, lin, lam, stats)
                if lin is None:
                    lin = self.fresh_jacobian(t, stats)
                    continue
                if stalled:
                    break
                steps += 1
                if steps < self.cfg.multistart_iterations:
                    lin = self.after_step(t, u, lin, stats["history"][-1]["rho"], stats)
                t = u
            if best is None or t.objective < best.objective:
                best = t
        return best if best is not None and best.objective < self.kept_below(s) else None

    def kept_below(self, s: State) -> float:
        """Phi below which a swap or multistart end point replaces ``s``."""
        return s.objective

    def polish(self, s: State, J: np.ndarray, stats: dict) -> tuple[State, np.ndarray]:
        """Parabolic moves along the weakest posterior directions, checked by full runs."""
        k = min(self.cfg.polish_directions, self.scale.size)
        for _ in range(self.cfg.polish_rounds if k else 0):
            cov = laplace_covariance(J, self.scale) / np.outer(self.scale, self.scale)
            lam, vec = np.linalg.eigh(cov)  # scaled variables: parameters and nuisances alike
            dirs = [self.scale * vec[:, -1 - d] * np.sqrt(lam[-1 - d]) for d in range(k)]
            z0 = self.z_of(s)
            probes = [np.clip(z0 + sg * d, self.lo, self.hi) for d in dirs for sg in (-1.0, 1.0)]
            states = self.full_runs(*zip(*[self.split(s, z) for z in probes], strict=True))
            stats["polish_runs"] += len(states)
            move = np.zeros_like(z0)
            for d, (lo, hi) in zip(dirs, zip(states[::2], states[1::2], strict=True), strict=True):
                a = 0.5 * (lo.objective + hi.objective) - s.objective
                b = 0.5 * (hi.objective - lo.objective)
                if a > 0 and np.isfinite(a + b):
                    move += float(np.clip(-b / (2.0 * a), -2.0, 2.0)) * d
            best = min(states, key=lambda t: t.objective)
            if np.any(move):
                (t,) = self.full_runs(*zip(self.split(s, np.clip(z0 + move, self.lo, self.hi))))
                stats["polish_runs"] += 1
                if t.objective < best.objective:
                    best = t
            if not best.objective < s.objective - self.cfg.chi2_tol:
                break
            stats["polish_moves"] += 1
            s = best
            J = self.jacobian(s)
            stats["iterations"] += 1
        return s, J

    def misfits(self, s: State) -> bool:
        """Whether the data at ``s`` are misfit: some residual block, or all data pooled, has
        chi2 above ``multistart_chi2`` per point and above its 99.9 % quantile under noise
        alone (chi2 with the block's size as degrees of freedom).

        Per block, because a pooled chi2 hides one block's misfit behind another's good fit
        (ca220-small seed 4, misaligned record: force 2.12 per point, survey 0.87, pooled
        1.90 under the threshold of 2; the descent stopped with pair 8's wires exchanged). The
        quantile keeps a small block (4 survey points: chi2/n > 2 by noise alone 9 % of the
        time) from starting multistarts on noise.
        """
        obs = self.p.observations
        r2 = s.residual_w**2
        slices = [*obs.block_slices, slice(0, obs.n_data)]
        for b in slices:
            n = b.stop - b.start
            chi2 = float(r2[b].sum())
            if n and chi2 > self.cfg.multistart_chi2 * n and chi2 > chi2_dist.ppf(0.999, n):
                return True
        return False
