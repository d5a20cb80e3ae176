"""Gauss-Newton through the MPI evaluator equals the serial run (observables travel too).

Runs serially (one rank) and under ``mpirun -n 2 python -m pytest -m mpi``.
"""

from __future__ import annotations

import numpy as np
import pytest

from inverse.evaluator import SerialEvaluator
from inverse.gn.run import identify_gn
from inverse.gn.state import GNProblem
from inverse.mpi_evaluator import ForwardFactory, mpi_evaluator
from inverse.record_observation import RecordObservation
from inverse.residuals import ObservationSet
from inverse.survey import Survey, SurveyObservation
from tests.support.gn_toys import DT, SPEED, butter_lowpass, toy_config

pytestmark = pytest.mark.mpi


@pytest.fixture
def pcomm(comm):
    c = comm.Dup()
    yield c
    c.Free()


def test_gn_on_ranks_equals_serial(pcomm):
    factory = ForwardFactory("tests.support.gn_toys:causal_toy_forward", {"n_spans": 1})
    toy = factory.build()
    par = toy.params
    rng = np.random.default_rng(1)
    truth = rng.uniform(-0.02, 0.02, len(par))
    x = toy.x
    rec = butter_lowpass(toy.raw_force(truth) + rng.normal(0, 2.0, x.size), DT)
    h = toy.height(truth) + rng.normal(0, 1e-3, x.size)
    rec_obs = RecordObservation(
        "ref",
        x,
        x,
        rec,
        (10, 100),
        SPEED,
        DT,
        2.0,
        butter_lowpass,
        contact_height=h,
        contact_height_std=1e-3,
    )
    pts = toy.survey_points
    sv = Survey(
        "s.csv",
        np.array([p[0] for p in pts]),
        tuple(p[1] for p in pts),
        tuple(p[2] for p in pts),
        toy.survey(truth) + rng.normal(0, 2e-3, len(pts)),
        np.full(len(pts), 2e-3),
    )
    prob = GNProblem(par, ObservationSet([rec_obs, SurveyObservation(sv)]))
    with mpi_evaluator(pcomm, factory, timeout=120) as ev:
        if ev is not None:
            got = identify_gn(prob, ev, config=toy_config())
            ref = identify_gn(prob, SerialEvaluator(factory.build()), config=toy_config())
            np.testing.assert_allclose(got.theta, ref.theta, rtol=0, atol=1e-9)
            np.testing.assert_allclose(got.covariance, ref.covariance, rtol=1e-9, atol=0)
            assert got.counts.to_dict() == ref.counts.to_dict()
            assert got.block_names == ("force:ref", "contact_height:ref", "survey:s.csv")
