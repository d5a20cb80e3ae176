"""One BO subproblem: warm start, batches, keep-only-if-better, counting and timing."""

from __future__ import annotations

import time

import numpy as np
import pytest

from common.errors import UserError
from inverse.bo.optimiser import BOConfig, optimise_subproblem

OPT = np.array([0.011, -0.007])
B = np.array([[-0.025, 0.025], [-0.025, 0.025]])


def rms_bowl(v):
    d = (np.asarray(v) - OPT) / 0.025
    return float(np.sqrt(d @ np.array([[1.0, 0.3], [0.3, 2.0]]) @ d + 1e-4))


class Counter:
    """Evaluator of the bowl that records its batch sizes; each batch takes ``delay`` s."""

    def __init__(self, delay: float = 0.0):
        self.sizes = []
        self.delay = delay

    def __call__(self, vals):
        self.sizes.append(len(vals))
        time.sleep(self.delay)
        return [rms_bowl(v) for v in vals]


CFG = BOConfig(
    n_calls=22,
    batch_size=4,
    acq_func="EI",
    acq_optimizer="sampling",
    xi=1e-4,
    n_initial_points=4,
    gp_restarts=0,
    n_points=2000,
    gp_noise=1e-8,
)


def test_finds_minimum_and_counts():
    ev = Counter(delay=0.02)
    t0 = time.perf_counter()
    r = optimise_subproblem(("a", "b"), B, np.zeros(2), rms_bowl(np.zeros(2)), ev, CFG, seed=1)
    wall = time.perf_counter() - t0
    assert ev.sizes == [4, 4, 4, 4, 4, 2]  # batches of batch_size, last one smaller
    assert r.n_simulations == 22 == len(r.errors)
    assert r.improved
    assert r.best_error == pytest.approx(rms_bowl(r.best_values))
    assert r.best_error < 0.1 * rms_bowl(np.zeros(2))
    assert np.max(np.abs(r.best_values - OPT)) < 0.002  # 8 % of the half range
    # the evaluator's 6 batches of 0.02 s are simulation time; both parts within the call's
    assert r.time_simulation >= 6 * 0.02 and r.time_ask_tell > 0
    assert r.time_ask_tell + r.time_simulation <= wall
    # same seed -> same candidates
    r2 = optimise_subproblem(("a", "b"), B, np.zeros(2), rms_bowl(np.zeros(2)), Counter(), CFG, 1)
    np.testing.assert_array_equal(r.values, r2.values)


def test_keeps_incumbent_if_nothing_better():
    inc = OPT.copy()
    e0 = rms_bowl(inc)
    cfg = BOConfig(n_calls=6, batch_size=3, acq_optimizer="sampling", gp_restarts=0)
    r = optimise_subproblem(("a", "b"), B, inc, e0, Counter(), cfg, seed=0)
    assert not r.improved and r.best_index == -1
    np.testing.assert_array_equal(r.best_values, inc)
    assert r.best_error == e0 and np.all(r.errors >= e0)


def test_failed_simulation_is_penalised_not_chosen():
    def ev(vals):
        return [float("inf") if v[0] > 0 else rms_bowl(v) for v in vals]

    cfg = BOConfig(n_calls=8, batch_size=4, acq_optimizer="sampling", gp_restarts=0)
    r = optimise_subproblem(("a", "b"), B, np.zeros(2), 10.0, ev, cfg, seed=0)
    assert np.isfinite(r.best_error) and r.best_values[0] <= 0


def test_limits_and_config_errors():
    with pytest.raises(ValueError, match="1..5 variables"):
        optimise_subproblem(
            tuple("abcdef"), np.tile(B[0], (6, 1)), np.zeros(6), 1.0, Counter(), CFG, 0
        )
    with pytest.raises(UserError, match="bo.acq_func"):
        BOConfig(acq_func="UCB")
    with pytest.raises(UserError, match="bo.n_calls"):
        BOConfig(n_calls=0)
    with pytest.raises(UserError, match=r"bo.nclls: unknown key"):
        BOConfig.from_dict({"nclls": 3})


def test_trust_region_shrinks_and_widens():
    from inverse.bo.optimiser import next_trust_radius, trust_box

    cfg = BOConfig(trust_shrink=0.25, trust_expand=3.0, trust_min=1e-3)
    c = np.array([0.02, -0.01])
    np.testing.assert_array_equal(trust_box(B, c, None), B)  # first visit: the full box
    np.testing.assert_allclose(
        trust_box(B, c, np.array([0.01, 0.01])), [[0.01, 0.025], [-0.02, 0.0]]
    )
    # kept incumbent: shrink by trust_shrink, not below trust_min
    np.testing.assert_allclose(next_trust_radius(B, np.zeros(2), cfg), [0.00625, 0.00625])
    small = np.array([[0.0, 0.001], [0.0, 0.001]])
    np.testing.assert_allclose(next_trust_radius(small, np.zeros(2), cfg), [1e-3, 1e-3])
    # a large accepted move widens it again
    np.testing.assert_allclose(next_trust_radius(small, np.array([0.004, -0.001]), cfg), 0.012)
    assert next_trust_radius(B, np.ones(2), BOConfig()) is None  # default: the paper's box
    for bad in ({"trust_shrink": 0.0}, {"trust_shrink": 1.5}, {"trust_min": -1.0},
                {"trust_expand": -1.0}):  # fmt: skip
        with pytest.raises(UserError, match="trust_"):
            BOConfig(**bad)
