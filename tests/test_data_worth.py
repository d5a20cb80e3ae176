"""Data worth: the predicted variance reduction of a survey point agrees with a refit."""

from __future__ import annotations

import numpy as np

from inverse.data_worth import greedy_data_worth, posterior_with
from inverse.evaluator import SerialEvaluator
from inverse.gn.run import identify_gn
from inverse.gn.state import GNProblem
from inverse.gn.window import jacobian_at
from inverse.record_observation import RecordObservation
from inverse.residuals import ObservationSet
from inverse.survey import Survey, SurveyObservation
from tests.support.gn_toys import (
    DT,
    SPEED,
    CausalToy,
    butter_lowpass,
    dropper_parameters,
    model_grid,
    survey_points_every,
    toy_config,
)


def test_rank_one_updates_equal_the_information_form():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(6, 6))
    C = np.linalg.inv(A @ A.T + np.eye(6))
    G = rng.normal(size=(4, 6)) * 3
    np.testing.assert_allclose(posterior_with(C, G), np.linalg.inv(np.linalg.inv(C) + G.T @ G),
                               rtol=1e-8, atol=1e-12)  # fmt: skip
    dw = greedy_data_worth(C, G, [0, 1, 2], 2)
    after = posterior_with(C, G[dw.order])
    np.testing.assert_allclose(dw.target_variance[-1], np.trace(after[:3, :3]), rtol=1e-10)
    np.testing.assert_allclose(np.diff(dw.target_variance), -dw.variance_reduction, rtol=1e-10)
    # the first pick removes the most target variance of all single candidates
    single = [np.trace(C[:3, :3]) - np.trace(posterior_with(C, G[k])[:3, :3]) for k in range(4)]
    assert dw.order[0] == int(np.argmax(single))


def test_top_ranked_survey_point_lowers_the_variance_as_predicted():
    par = dropper_parameters(n_spans=1)
    pts = survey_points_every(2.0, 22.0, 70.0)
    toy = CausalToy(par, model_grid(110.0), survey_points=pts)
    x = toy.x
    rng = np.random.default_rng(7)
    truth = rng.uniform(-0.02, 0.02, len(par))
    rec = butter_lowpass(toy.raw_force(truth) + rng.normal(0, 8.0, x.size), DT)
    force = RecordObservation("ref", x, x, rec, (10, 100), SPEED, DT, 8.0, butter_lowpass,
                              estimate=())  # fmt: skip
    ev = SerialEvaluator(toy)
    res0 = identify_gn(GNProblem(par, ObservationSet([force])), ev, config=toy_config())
    std = 2e-3
    values = toy.survey(truth) + rng.normal(0, std, len(pts))

    def survey(idx):
        idx = list(idx)
        xs = np.array([pts[k][0] for k in idx])
        wires = tuple(pts[k][1] for k in idx)
        quantities = tuple(pts[k][2] for k in idx)
        return Survey("s.csv", xs, wires, quantities, values[idx], np.full(len(idx), std))

    cand = GNProblem(par, ObservationSet([SurveyObservation(survey(range(len(pts))))]))
    rows, _ = jacobian_at(cand, ev, res0.theta, config=toy_config())
    n = len(par)
    dw = greedy_data_worth(res0.covariance[:n, :n], rows, np.arange(n), 3)
    assert dw.variance_reduction[0] > 0.05 * dw.target_variance[0]  # a point worth having
    best = int(dw.order[0])
    toy.survey_points = [pts[best]]
    res1 = identify_gn(
        GNProblem(par, ObservationSet([force, SurveyObservation(survey([best]))])),
        ev,
        config=toy_config(),
    )
    actual = np.trace(res0.covariance[:n, :n]) - np.trace(res1.covariance[:n, :n])
    assert abs(actual - dw.variance_reduction[0]) <= 0.1 * dw.variance_reduction[0]
