"""Broyden updates of the Gauss-Newton Jacobian between fresh ones (GNConfig.jacobian_updates):
the secant condition, and an identification that ends within its posterior std of the one with
a fresh Jacobian after every step, for fewer Jacobian columns."""

from __future__ import annotations

import numpy as np

from inverse.evaluator import SerialEvaluator
from inverse.gn.descent import broyden_update
from inverse.gn.run import identify_gn
from inverse.gn.state import GNProblem
from inverse.record_observation import RecordObservation
from inverse.residuals import ObservationSet
from tests.support.gn_toys import (
    DT,
    SPEED,
    CausalToy,
    butter_lowpass,
    dropper_parameters,
    model_grid,
    toy_config,
)


def test_broyden_update_meets_the_secant_condition_and_leaves_orthogonal_directions():
    rng = np.random.default_rng(5)
    J = rng.normal(size=(40, 6))
    scale = np.array([1.0, 2.0, 0.5, 1.0, 3.0, 1.0])
    dz = rng.normal(size=6)
    dr = rng.normal(size=40)
    Jn = broyden_update(J, dz, dr, scale)
    np.testing.assert_allclose(Jn @ dz, dr, rtol=1e-12, atol=1e-12)
    # a direction orthogonal to dz in the prior-scaled metric keeps its derivative
    u = rng.normal(size=6)
    w = dz / scale**2
    u -= (u @ w) / (dz @ w) * dz
    np.testing.assert_allclose(Jn @ u, J @ u, rtol=1e-10, atol=1e-12)
    assert broyden_update(J, np.zeros(6), dr, scale) is J  # no step: nothing to learn


def test_updated_jacobians_end_within_the_posterior_std_of_fresh_ones_for_fewer_columns():
    par = dropper_parameters()
    x = model_grid(160.0)
    toy = CausalToy(par, x, nonlinear=0.3)
    moved, saved = [], []
    for seed in range(3):
        rng = np.random.default_rng(700 + seed)
        truth = rng.uniform(-0.02, 0.02, len(par))
        raw = toy.raw_force(truth) + rng.normal(0.0, 2.0, x.size)
        obs = RecordObservation(
            "ref", x, x, butter_lowpass(raw, DT), (10, 150), SPEED, DT, 2.0, butter_lowpass,
            estimate=("offset",),
        )  # fmt: skip
        prob = GNProblem(par, ObservationSet([obs]))
        fresh = identify_gn(prob, SerialEvaluator(toy), config=toy_config(jacobian_updates=0))
        upd = identify_gn(prob, SerialEvaluator(toy), config=toy_config(jacobian_updates=4))
        n = len(par)
        assert sum(w.iterations for w in upd.windows) < sum(w.iterations for w in fresh.windows)
        moved.append(np.max(np.abs(upd.theta - fresh.theta) / fresh.std[:n]))
        saved.append(fresh.counts.restarted_runs - upd.counts.restarted_runs)
        # the final Jacobian (and so the posterior) is a fresh one: the same covariance where
        # both runs end at the same point, close where they end within a fraction of sigma
        np.testing.assert_allclose(upd.std, fresh.std, rtol=0.05)
    assert max(moved) < 0.2, moved
    assert min(saved) > 0, saved
