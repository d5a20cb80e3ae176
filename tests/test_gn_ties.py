"""The pair-mean reparametrisation of Gauss-Newton (``inverse.gn.ties``) and its stage."""

from __future__ import annotations

import numpy as np

from inverse.evaluator import EvalRequest, SerialEvaluator
from inverse.gn.run import identify_gn
from inverse.gn.state import GNProblem
from inverse.gn.ties import TiedEvaluator, pair_tie
from inverse.record_observation import RecordObservation
from inverse.residuals import ObservationSet
from tests.support.gn_toys import DT, SPEED, LinearToy, dropper_parameters, model_grid, toy_config

TIGHT = toy_config(xtol=1e-12, ftol=1e-15, chi2_tol=0.0, max_iterations=10, max_swap_rounds=0)


def test_pair_tie_keeps_half_differences_and_the_prior_of_a_mean():
    par = dropper_parameters(n_spans=1, positions=3)
    theta = np.array([0.010, 0.004, -0.020, 0.024, 0.0, 0.002])
    tie = pair_tie(par, theta)
    assert tie.T.shape == (6, 3)
    np.testing.assert_allclose(tie.project(theta), [0.007, 0.002, 0.001])
    np.testing.assert_allclose(tie.expand(tie.project(theta)), theta, atol=1e-15)
    np.testing.assert_allclose(tie.base, [0.003, -0.003, -0.022, 0.022, -0.001, 0.001])
    assert tie.reduced.names == ("L_d.s01.p1.mean", "L_d.s01.p2.mean", "L_d.s01.p3.mean")
    np.testing.assert_allclose(tie.reduced.prior_std, 0.0125 / np.sqrt(2))
    # each wire of a tied pair stays within +-25 mm: pair 2 (half-difference 22 mm) has 3 mm
    np.testing.assert_allclose(tie.reduced.lower[1], -0.003)
    np.testing.assert_allclose(tie.reduced.upper[1], 0.003)


def test_tied_evaluator_expands_theta_and_incumbent():
    par = dropper_parameters(n_spans=1, positions=2)
    tie = pair_tie(par, np.array([0.002, 0.0, 0.0, -0.004]))
    seen = []

    def forward(req):
        seen.append(req)
        from inverse.evaluator import ForwardResult

        return ForwardResult(np.zeros(1), 1e-9, {})

    TiedEvaluator(SerialEvaluator(forward), tie).map(
        [EvalRequest(np.array([0.01, 0.0]), 5.0, np.array([0.0, 0.001]))]
    )
    np.testing.assert_allclose(seen[0].theta, [0.011, 0.009, 0.002, -0.002])
    np.testing.assert_allclose(seen[0].incumbent, [0.001, -0.001, 0.003, -0.001])
    assert seen[0].restart_x == 5.0


def test_pair_mean_stage_ends_at_the_same_linear_least_squares_solution():
    par = dropper_parameters()
    x = model_grid(160.0)
    toy = LinearToy(par, x, seed=4)
    rng = np.random.default_rng(8)
    truth = rng.uniform(-0.02, 0.02, len(par))
    obs = RecordObservation(
        "ref", x, x, toy.base + toy.G @ truth + rng.normal(0, 2.0, x.size), (10.0, 150.0),
        SPEED, DT, 2.0, estimate=(),
    )  # fmt: skip
    prob = GNProblem(par, ObservationSet([obs]))
    plain = identify_gn(prob, SerialEvaluator(toy), config=TIGHT)
    staged_cfg = toy_config(**{**TIGHT.to_dict(), "pair_means_first": True})
    staged = identify_gn(prob, SerialEvaluator(toy), config=staged_cfg)
    assert [w.stage for w in staged.windows] == ["pairs", "all"]
    np.testing.assert_allclose(staged.theta, plain.theta, atol=1e-9)
    np.testing.assert_allclose(staged.std, plain.std, rtol=1e-9)
    # the pair stage alone reached the least-squares pair means given the start's differences
    pairs = staged.windows[0]
    assert pairs.accepted_steps >= 1
    assert np.all(pairs.theta[0::2] == pairs.theta[1::2])  # design differences (0) kept


def test_swap_candidates_are_runs_of_consecutive_pairs_and_the_mirror_image():
    from inverse.gn.window import Window
    from inverse.replay import ReplayingEvaluator

    par = dropper_parameters(n_spans=1, positions=4)  # 4 pairs
    x = model_grid(80.0)
    toy = LinearToy(par, x, seed=1)
    obs = RecordObservation("ref", x, x, toy.base.copy(), (5.0, 75.0), SPEED, DT, 2.0,
                            estimate=())  # fmt: skip
    prob = GNProblem(par, ObservationSet([obs]))
    theta = np.array([0.01, -0.01, 0.004, 0.0, -0.02, 0.02, 0.003, 0.006])
    for length, n_blocks in ((8, 10), (2, 7 + 1), (1, 4 + 1)):  # runs (+ the mirror image)
        cfg = toy_config(swap_block_length=length)
        win = Window(prob, ReplayingEvaluator(SerialEvaluator(toy)), cfg, np.arange(8))
        (s,) = win.full_runs([theta], [np.zeros(0)])
        _, n, ranked = win.swap_trial(s)
        assert n >= n_blocks and len(ranked) == n_blocks
        mirror = theta.reshape(4, 2)[:, ::-1].reshape(-1)
        np.testing.assert_array_equal(ranked[0].theta, mirror)  # the mirror is the first start
        rest = [t.objective for t in ranked[1:]]
        assert rest == sorted(rest)


def test_multistart_starts_are_ranked_by_the_refit_the_relabelled_jacobian_predicts():
    """With the incumbent's Jacobian, the candidates after the mirror image are ordered by the
    Phi of a Gauss-Newton step from each, with the swapped pairs' columns exchanged: the least
    squares minimum computed here independently (lambda0 tiny, no bound active)."""
    from inverse.gn.window import Window
    from inverse.replay import ReplayingEvaluator

    par = dropper_parameters(n_spans=1, positions=4)
    x = model_grid(80.0)
    toy = LinearToy(par, x, seed=2)
    truth = np.array([0.01, -0.01, 0.004, 0.0, -0.02, 0.02, 0.003, 0.006])
    force = toy.base + toy.G @ truth
    obs = RecordObservation("ref", x, x, force, (5.0, 75.0), SPEED, DT, 2.0, estimate=())
    prob = GNProblem(par, ObservationSet([obs]))
    cfg = toy_config(lambda0=1e-12)
    win = Window(prob, ReplayingEvaluator(SerialEvaluator(toy)), cfg, np.arange(8))
    start = truth.reshape(4, 2)[:, ::-1].reshape(-1) * 0.5  # labels exchanged, halved
    (s,) = win.full_runs([start], [np.zeros(0)])
    J = win.jacobian(s)
    _, _, by_phi = win.swap_trial(s)
    _, _, by_refit = win.swap_trial(s, J)
    np.testing.assert_array_equal(by_refit[0].theta, by_phi[0].theta)  # the mirror stays first

    def refit(t):
        swapped = [p for p in par.pairs if t.theta[p[0]] != s.theta[p[0]]]
        Jb = J.copy()
        for i, j in swapped:
            Jb[:, [i, j]] = J[:, [j, i]]
        A = np.vstack([Jb, np.diag(1.0 / par.prior_std)])
        b = np.concatenate([t.residual_w, (t.theta - par.prior_mean) / par.prior_std])
        dz = np.linalg.lstsq(A, -b, rcond=None)[0]
        return float(np.sum((b + A @ dz) ** 2))

    predicted = [refit(t) for t in by_refit[1:]]
    assert np.all(np.diff(predicted) >= -1e-9 * max(predicted))
    # the two orders differ here: the relabelled refit is not the candidate's own Phi
    assert [t.theta.tolist() for t in by_refit] != [t.theta.tolist() for t in by_phi]
