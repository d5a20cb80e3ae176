"""The Gauss-Newton step at a bound: a variable the damped step would carry past its bound is
fixed there and the others are solved again, so the step stays a descent step of the linear
model; on a linear problem it is the bound-constrained least-squares minimum."""

from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear

from inverse.evaluator import EvalRequest, SerialEvaluator
from inverse.gn.run import identify_gn
from inverse.gn.state import GNProblem, State
from inverse.gn.window import Window
from inverse.record_observation import RecordObservation
from inverse.replay import ReplayingEvaluator
from inverse.residuals import ObservationSet
from tests.support.gn_toys import DT, SPEED, LinearToy, dropper_parameters, model_grid, toy_config

BOUND = 0.025  # m


def _problem(mix: float = -0.5, first: float = 0.06, std: float = 0.2):
    """Twin droppers of one span, the second column of the first pair mixed with the first
    (``mix``); the truth puts the first dropper at ``first`` (m), past its bound, the others
    inside; the force's raw noise std ``std`` (N)."""
    par = dropper_parameters(n_spans=1, positions=4, bound=BOUND)
    x = model_grid(80.0)
    toy = LinearToy(par, x, seed=2)
    toy.G[:, 1] = toy.G[:, 0] + mix * toy.G[:, 1]  # the pair's two columns almost equal
    truth = np.array([first, -0.01, 0.004, -0.006, 0.01, 0.002, -0.003, 0.005])
    rec = toy.base + toy.G @ truth
    obs = RecordObservation("ref", x, x, rec, (5.0, 75.0), SPEED, DT, std, estimate=())
    return par, toy, GNProblem(par, ObservationSet([obs]))


def _constrained_minimum(win: Window, s: State, J: np.ndarray):
    """The bound-constrained minimum of the linear model of Phi at ``s`` (scipy's lsq_linear)."""
    z = win.z_of(s)
    A = np.vstack([J, np.diag(1.0 / win.scale)])
    b = np.concatenate([s.residual_w, (z - win.mean) / win.scale])
    sol = lsq_linear(A, -b, bounds=(win.lo - z, win.hi - z), tol=1e-14, lsmr_tol="auto")
    return sol.x, float(b @ b - np.sum((b + A @ sol.x) ** 2))


def test_a_step_past_a_bound_is_solved_again_not_clipped():
    par, toy, prob = _problem()
    cfg = toy_config(max_step=None)
    win = Window(prob, ReplayingEvaluator(SerialEvaluator(toy)), cfg, np.arange(len(par)))
    theta0 = np.zeros(len(par))
    s = State(prob, theta0, np.zeros(0), toy(EvalRequest(theta0)))
    J = win.jacobian(s)
    dz, predicted, slope = win._steps(s, J)(0.0)
    assert np.all(win.z_of(s) + dz <= win.hi) and np.all(win.z_of(s) + dz >= win.lo)
    assert dz[0] == BOUND  # the first dropper stops at its bound
    best, best_predicted = _constrained_minimum(win, s, J)
    np.testing.assert_allclose(dz, best, atol=1e-9)  # m
    assert predicted == np.float64(predicted) and abs(predicted - best_predicted) < 1e-6 * abs(
        best_predicted
    )
    assert slope < 0.0
    # clipping the unconstrained step instead predicts less: 17 040 against 22 520
    z = win.z_of(s)
    A = np.vstack([J, np.diag(1.0 / win.scale)])
    b = np.concatenate([s.residual_w, (z - win.mean) / win.scale])
    free = np.linalg.solve(A.T @ A, -A.T @ b)
    clipped = np.clip(z + free, win.lo, win.hi) - z
    assert float(b @ b - np.sum((b + A @ clipped) ** 2)) < 0.8 * predicted


def test_a_linear_problem_with_its_optimum_on_a_bound_is_solved_to_the_constrained_minimum():
    par, toy, prob = _problem()
    res = identify_gn(prob, SerialEvaluator(toy), config=toy_config(jacobian_updates=0))
    assert res.theta[0] == res.theta[1] == BOUND  # the constrained minimum has the pair there
    assert res.at_bound[:2].all() and not res.at_bound[2:].any()
    win = Window(prob, ReplayingEvaluator(SerialEvaluator(toy)), toy_config(), np.arange(len(par)))
    theta0 = np.zeros(len(par))
    s = State(prob, theta0, np.zeros(0), toy(EvalRequest(theta0)))
    best, best_predicted = _constrained_minimum(win, s, win.jacobian(s))
    np.testing.assert_allclose(res.theta, best, atol=1e-6)  # m
    assert res.objective <= s.objective - best_predicted + 1e-6 * s.objective
