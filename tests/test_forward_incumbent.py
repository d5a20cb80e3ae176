"""The forward's candidate static solve starts from its incumbent's state (issue 11): the same
equilibrium as the solve from the design, in fewer Newton iterations, whichever process runs it."""

from __future__ import annotations

import numpy as np

from inverse.evaluator import EvalRequest
from tests.conftest import fe_spec


def _forward(fe_reference):
    from problem.forward import make_forward
    from problem.identification import build_problem

    folder, cache, ref = fe_reference
    problem = build_problem(fe_spec(cache, ref))
    names = list(problem.layout.names)
    spec = problem.forward_factory.kwargs["spec"]
    return make_forward(spec, names), len(names)


def test_candidate_static_from_the_incumbent_equals_the_solve_from_the_design(fe_reference):
    fwd, n = _forward(fe_reference)
    inc = np.zeros(n)
    inc[::3] = 0.004  # m: an incumbent a few millimetres off the design
    cand = inc.copy()
    cand[1] += 0.002  # m: one dropper moved by 2 mm
    inc_full, cand_full = fwd.full_theta(inc), fwd.full_theta(cand)
    from_design = fwd.static_state(cand_full)
    from_incumbent = fwd.static_state(cand_full, inc_full)
    assert np.max(np.abs(from_design.u - fwd.static_state(inc_full).u)) > 1e-4  # m: it moves
    assert np.max(np.abs(from_incumbent.u - from_design.u)) < 1e-9  # m
    assert from_incumbent.report.iterations < from_design.report.iterations
    # through the evaluator interface: the request's incumbent is used, the force agrees
    a = fwd(EvalRequest(cand, incumbent=inc, restart_x=None))
    b = fwd(EvalRequest(cand))
    assert np.max(np.abs(a.force - b.force)) < 1e-6  # N


def test_a_run_asked_to_stop_equals_the_whole_run_before_it(fe_reference):
    """``stop_x``: the candidate's run ends a guard past it, NaN from it on; before it the
    filtered force is the whole run's (the filter's edge transient stays in the guard)."""
    fwd, n = _forward(fe_reference)
    inc = np.zeros(n)
    cand = inc.copy()
    cand[2] += 0.002  # m
    x = fwd.x_grid
    restart, stop = float(x[0] + 0.3 * (x[-1] - x[0])), float(x[0] + 0.6 * (x[-1] - x[0]))
    whole = fwd(EvalRequest(cand, restart_x=restart, incumbent=inc))
    short = fwd(EvalRequest(cand, restart_x=restart, incumbent=inc, stop_x=stop))
    before, after = x < stop, x >= stop
    assert np.all(np.isnan(short.force[after])) and not np.any(np.isnan(short.force[before]))
    diff = np.max(np.abs(short.force[before] - whole.force[before]))
    assert diff < 1e-6  # N (3.3e-7 N measured with the 20 m guard)


def test_a_restart_from_the_short_incumbent_run_equals_one_from_the_whole_run(fe_reference):
    """The incumbent's run kept for restarts stops just past the restart point; a candidate
    restarted from it equals one restarted from the incumbent's whole run."""
    from fem.dynamics import simulate
    from fem.run_settings import RunSettings

    fwd, n = _forward(fe_reference)
    inc = np.zeros(n)
    cand = inc.copy()
    cand[0] += 0.002  # m
    x = fwd.x_grid
    restart = float(x[0] + 0.3 * (x[-1] - x[0]))
    short = fwd(EvalRequest(cand, restart_x=restart, incumbent=inc))
    s = fwd.setup
    run = RunSettings(n_modes=s.n_modes)
    whole_base = simulate(s.model, fwd.static_state(fwd.full_theta(inc)), s.basis, run,
                          save_state_at=restart, basis_static=s.nominal)  # fmt: skip
    assert float(whole_base.x[-1]) > restart + 50.0
    ds = simulate(s.model, fwd.static_state(fwd.full_theta(cand)), s.basis, run,
                  state=whole_base, history=whole_base, basis_static=s.nominal)  # fmt: skip
    np.testing.assert_allclose(short.force, fwd.force(ds), rtol=0, atol=1e-9)
