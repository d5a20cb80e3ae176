"""Global model parameters calibrated with the geometry (``--calibrate``) and the linearised
bias of the uncalibrated ones (``--bias``).

Toy: a parameter that acts on the whole record is free in every window, its columns are full
runs, and Gauss-Newton recovers it with the exact linear posterior. FE (ca220-small, span 3):
a record made with a 15 % heavier head, identified with the standard case and ``--calibrate
mass.0``, gives the head mass back within 2 sigma. Bad ``--calibrate`` input is a one-line
error naming the value and the allowed names.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from common.errors import UserError
from fem.case import load_case
from inverse.evaluator import SerialEvaluator
from inverse.gn.parameters import GNParameters
from inverse.gn.plan import gn_steps
from inverse.gn.run import identify_gn
from inverse.gn.state import GNProblem
from inverse.gn.ties import pair_tie
from inverse.record_observation import RecordObservation
from inverse.residuals import ObservationSet
from problem.calibration import (
    GLOBAL_NAMES,
    calibrated_parameters,
    global_names_of,
    parse_calibrate,
    with_globals,
)
from tests.conftest import FE_F_MAX_HZ
from tests.support.gn_toys import DT, SPEED, LinearToy, dropper_parameters, model_grid, toy_config


def _with_global(rel_std: float = 0.2) -> GNParameters:
    (g,) = parse_calibrate(f"mass.0:{rel_std}", load_case("ca220-small"))
    return calibrated_parameters(dropper_parameters(), (g,), 10.0)


class _Recording:
    """A forward that keeps every request it answers."""

    def __init__(self, forward):
        self.forward = forward
        self.requests = []

    def __call__(self, req):
        self.requests.append(req)
        return self.forward(req)


def test_whole_record_parameter_is_free_in_every_window_and_recovered_exactly():
    par = _with_global()
    x = model_grid(160.0)
    toy = LinearToy(par, x, seed=4)
    toy.G[:, -1] = 30.0 * np.sin(x / 3.0)  # N per unit relative deviation, all along
    truth = np.concatenate([np.random.default_rng(1).normal(0, 0.008, len(par) - 1), [0.15]])
    raw_std = 1.5
    rng = np.random.default_rng(7)
    obs = RecordObservation("ref", x, x, toy.base + toy.G @ truth + rng.normal(0, raw_std, x.size),
                            (10.0, 150.0), SPEED, DT, raw_std, None, estimate=())  # fmt: skip
    prob = GNProblem(par, ObservationSet([obs]))
    tight = {"xtol": 1e-12, "ftol": 1e-15, "chi2_tol": 0.0, "max_iterations": 10}
    steps = gn_steps(prob, toy_config(window_size=1, **tight))
    assert [s.spans for s in steps] == [(1,), (2,), (1, 2)]  # no window of its own
    assert list(par.window_free((1,))) == [*range(8), 16]
    rec = _Recording(toy)
    res = identify_gn(prob, SerialEvaluator(rec), config=toy_config(window_size=None, **tight))
    columns = [r for r in rec.requests if r.jacobian]
    moved = [r for r in columns if r.theta[-1] != r.incumbent[-1]]
    assert moved and all(r.restart_x is None and r.stop_x is None for r in moved)
    assert all(r.restart_x is not None for r in columns if r.theta[-1] == r.incumbent[-1])
    fb = obs.blocks[0]
    G = toy.G[np.searchsorted(x, fb.x)]
    cov = np.linalg.inv(G.T @ G / raw_std**2 + np.diag(1.0 / par.prior_std**2))
    mean = cov @ G.T @ (fb.observed - toy.base[np.searchsorted(x, fb.x)]) / raw_std**2
    assert res.theta[-1] == pytest.approx(mean[-1], abs=1e-6)
    assert abs(res.theta[-1] - 0.15) < 2 * np.sqrt(cov[-1, -1])
    assert res.std[len(par) - 1] == pytest.approx(np.sqrt(cov[-1, -1]), rel=1e-5)


def test_pair_tie_keeps_the_whole_record_flag_and_step():
    par = _with_global(0.3)
    tie = pair_tie(par, par.prior_mean)
    red = tie.reduced
    assert red.whole_record.tolist() == [False] * 8 + [True]
    assert red.fd_step[-1] == pytest.approx(0.05 * 0.3)
    assert np.isnan(red.fd_step[:-1]).all()


def test_calibrate_parsing_defaults_overrides_and_the_pantograph():
    case = load_case("ca220-small")
    gs = parse_calibrate("mass.0, contact_stiffness:0.1", case)
    assert [g.spec for g in gs] == ["mass.0:0.2", "contact_stiffness:0.1"]
    assert gs[0].value == case.pantograph.mass[0]
    p = with_globals(case.pantograph, {"mass.0": 8.0, "static_force": 150.0})
    assert p.mass == (8.0, *case.pantograph.mass[1:]) and p.static_force == 150.0
    # the dampers the case leaves at zero have no relative std
    assert "damping.0" not in global_names_of(case) and "damping.2" in global_names_of(case)
    assert set(global_names_of(case)) <= set(GLOBAL_NAMES)


@pytest.mark.parametrize(
    "text, words",
    [
        ("mass.3", ["'mass.3'", "unknown", "mass.0", "contact_stiffness"]),
        ("head", ["'head'", "allowed", "static_force"]),
        ("mass.0:0", ["'mass.0:0'", "(0, 1]", "allowed", "mass.0"]),
        ("mass.0:-0.1", ["'mass.0:-0.1'", "(0, 1]"]),
        ("mass.0:abc", ["'abc'", "not a number", "allowed"]),
        ("damping.0", ["damping.0", "value is 0", "damping.2"]),
        ("speed", ["speed", "stretch"]),
    ],
)
def test_bad_calibrate_is_a_user_error_naming_value_and_names(text, words):
    with pytest.raises(UserError) as e:
        parse_calibrate(text, load_case("ca220-small"))
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_bad_calibrate_on_the_command_line_is_one_line(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "catenary", "identify", "ca220-small", "--reference",
         str(tmp_path / "none.nc"), "--algorithm", "GN", "--calibrate", "mass.0,masss.1:0.2",
         "--out", str(tmp_path / "x.nc"), "--no-cache"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "--calibrate" in lines[0] and "'masss.1'" in lines[0] and "mass.1" in lines[0]


@pytest.mark.slow
def test_calibrated_head_mass_comes_back_within_two_sigma(tmp_path, capsys, basis_cache):
    """A record made with the head 15 % heavier (force with 2 N raw noise, survey of both
    contact wires at every dropper, 1 mm), identified with the standard case (measured:
    8.1888 +- 0.0027 kg for 8.188 kg, droppers 0.27 mm RMS, 116 simulations)."""
    from catenary.cli import main
    from fem.cases import __file__ as cases_init

    src = (Path(cases_init).parent / "ca220-small.toml").read_text()
    heavy = src.replace("mass = [7.12, 6.0, 5.8]", "mass = [8.188, 6.0, 5.8]")
    assert heavy != src
    case = tmp_path / "heavy.toml"
    case.write_text(heavy)
    cache = basis_cache  # content-addressed: the heavy case gets its own basis if it needs one
    ref = tmp_path / "ref.nc"
    common = ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(cache)]
    # seed 1 (seed 3, 7.6 % contact loss with the heavy head, stalls at force chi2/nu 63)
    argv = ["synth", str(case), "--seed", "1", "--dropper-spans", "3:3", "--survey", "droppers"]
    argv += ["--survey-std", "1e-3", "--survey-exact", "--noise-std", "2", "--out", str(ref)]
    assert main([*argv, *common]) == 0
    cfg = tmp_path / "gn.toml"
    cfg.write_text(
        'calibrate = "mass.0"\n[gn]\nmax_iterations = 24\ncutoffs = []\nmax_swap_rounds = 0\n'
        "multistart_starts = 0\npolish_directions = 0\ncurvature_directions = 0\n"
        "hessian_max_variables = 0\n"
    )
    out = tmp_path / "gn.nc"
    argv = ["identify", "ca220-small", "--reference", str(ref), "--survey"]
    argv += [str(tmp_path / "ref.survey.csv"), "--algorithm", "GN", "--spans", "3:3"]
    argv += ["--config", str(cfg), "--out", str(out), *common]
    assert main(argv) == 0
    with xr.open_dataset(out) as ds:
        assert list(ds.calibrated.values) == ["mass.0"]
        est, std = float(ds.global_estimate[0]), float(ds.global_posterior_std[0])
        assert float(ds.global_true_value[0]) == pytest.approx(8.188)
        assert float(ds.global_prior_value[0]) == pytest.approx(7.12)
        assert abs(est - 8.188) < 2 * std, (est, std)
        assert std < 0.5 * float(ds.global_prior_std[0])  # the force tells the head mass
        assert str(ds.calibrated_units.values[0]) == "kg"
        assert ds.sizes["parameter"] == 16  # the geometry alone on `parameter`
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    row = next(ln for ln in capsys.readouterr().out.splitlines() if ln.strip().startswith("mass.0"))
    assert f"{est:.6g}" in row and "8.188" in row and row.rstrip().endswith("kg")


def test_forward_runs_a_candidate_with_its_pantograph_and_never_restarts_it(fe_reference):
    """A request's global deviation gives the run of the case with that pantograph value (the
    same basis); zero deviation is the plain forward, bit for bit; a candidate whose global
    value differs from its incumbent's is a full run, not a restart."""
    from dataclasses import replace

    from fem.dynamics import simulate
    from fem.run_settings import RunSettings
    from inverse.evaluator import EvalRequest
    from problem.forward import make_forward
    from problem.identification import build_problem
    from tests.conftest import fe_spec

    folder, cache, ref = fe_reference
    problem = build_problem(fe_spec(cache, ref))
    names = list(problem.layout.names)
    spec = problem.forward_factory.kwargs["spec"]
    plain = make_forward(spec, names)
    fwd = make_forward(spec, names, global_names=["mass.0", "contact_stiffness"])
    n = len(names)
    geo = np.zeros(n)
    geo[::3] = 0.004  # m
    zero = fwd(EvalRequest(np.concatenate([geo, [0.0, 0.0]])))
    assert np.array_equal(zero.force, plain(EvalRequest(geo)).force)
    heavy = fwd(EvalRequest(np.concatenate([geo, [0.15, 0.0]])))
    s = fwd.setup
    case = replace(s.case, pantograph=with_globals(s.case.pantograph, {"mass.0": 7.12 * 1.15}))
    static = fwd.static_state(fwd.full_theta(geo))
    run = simulate(replace(s.model, case=case), static, s.basis, RunSettings(n_modes=s.n_modes),
                   basis_static=s.nominal)  # fmt: skip
    assert np.max(np.abs(heavy.force - fwd.force(run))) < 1e-9  # N
    assert np.sqrt(np.mean((heavy.force - zero.force) ** 2)) > 0.5  # N: the head mass matters
    x = fwd.x_grid
    restart = float(x[0] + 0.4 * (x[-1] - x[0]))
    inc = np.concatenate([geo, [0.0, 0.0]])
    col = EvalRequest(np.concatenate([geo, [0.15, 0.0]]), restart, inc, None, False, True)
    assert not fwd.batchable(col)
    before = fwd.n_restarts
    fwd(col)
    assert fwd.n_restarts == before
