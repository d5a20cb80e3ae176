"""Record nuisances (offset, shift, stretch), the speed check and the contact-height trace."""

from __future__ import annotations

import numpy as np
import pytest

from common.errors import UserError
from inverse.evaluator import SerialEvaluator
from inverse.gn.run import identify_gn
from inverse.gn.state import GNProblem
from inverse.nuisance import alignment_jacobian, check_speed_variation, sample_aligned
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


def test_alignment_jacobian_matches_finite_differences():
    xs = np.linspace(0, 100, 4001)
    sig = 140 + 15 * np.sin(2 * np.pi * xs / 55) + 3 * np.sin(xs / 2.1)
    xr = np.linspace(20, 80, 50)
    shift, stretch, anchor = 0.2, 0.001, 50.0
    d_shift, d_stretch = alignment_jacobian(xs, sig, xr, shift, stretch, anchor)
    h, k = 1e-4, 1e-6
    fd_shift = (
        sample_aligned(xs, sig, xr, shift + h, stretch, anchor)
        - sample_aligned(xs, sig, xr, shift - h, stretch, anchor)
    ) / (2 * h)
    fd_stretch = (
        sample_aligned(xs, sig, xr, shift, stretch + k, anchor)
        - sample_aligned(xs, sig, xr, shift, stretch - k, anchor)
    ) / (2 * k)
    np.testing.assert_allclose(d_shift, fd_shift, rtol=0.02, atol=1e-2)
    np.testing.assert_allclose(d_stretch, fd_stretch, rtol=0.02, atol=0.5)


def _fit(par, toy, x_rec, force_rec, sector):
    obs = RecordObservation("ref", toy.x, x_rec, force_rec, sector, SPEED, DT, 2.0, butter_lowpass)
    return identify_gn(
        GNProblem(par, ObservationSet([obs])), SerialEvaluator(toy), config=toy_config()
    )


def test_shifted_stretched_offset_record_gives_back_its_nuisances_and_the_same_droppers():
    par = dropper_parameters()
    toy = CausalToy(par, model_grid(200.0))
    rng = np.random.default_rng(17)
    truth = rng.uniform(-0.02, 0.02, len(par))
    model_force = toy.force(truth)
    x_rec = np.arange(0.0, 190.0, SPEED * DT)
    noise = butter_lowpass(rng.normal(0.0, 2.0, x_rec.size), DT)
    sector = (15.0, 165.0)
    anchor = 0.5 * (sector[0] + sector[1])
    shift, stretch, offset = 0.3, 0.002, 5.0
    x_model = anchor + (x_rec - shift - anchor) / (1 + stretch)
    shifted = np.interp(x_model, toy.x, model_force) + offset + noise
    aligned = np.interp(x_rec, toy.x, model_force) + noise

    res = _fit(par, toy, x_rec, shifted, sector)
    ref = _fit(par, toy, x_rec, aligned, sector)
    n = len(par)
    q, sq = res.nuisance, res.std[n:]
    assert res.names[n:] == ("offset:ref", "shift:ref", "stretch:ref")
    for value, est, std in zip((offset, shift, stretch), q, sq, strict=True):
        assert abs(est - value) < 2 * std
    # determined (prior std 1 m and 0.005), well below the values to recover
    assert sq[1] < 0.3 / 5 and sq[2] < 0.002 / 2
    # the data points sample the signal 0.3 m apart from the aligned ones: not identical, but
    # well inside the posterior std (measured: at most 0.55 std for this seed)
    assert np.all(np.abs(res.theta - ref.theta) < ref.std[:n])
    e_res = np.sqrt(np.mean((res.theta - truth) ** 2))
    e_ref = np.sqrt(np.mean((ref.theta - truth) ** 2))
    assert e_res == pytest.approx(e_ref, rel=0.2)


def test_speed_variation_check():
    t = np.linspace(0, 10, 2001)
    x = 100 + SPEED * t
    assert check_speed_variation("r.nc", t, x, (150, 600)) < 1e-9
    v = SPEED * (1 + 0.03 * t / 10)  # +3 % over the record
    x = 100 + np.concatenate([[0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    with pytest.raises(UserError, match=r"r.nc: speed: varies by 2\.\d % .*allowed 2 %"):
        check_speed_variation("r.nc", t, x, (150, 600))
    assert check_speed_variation("r.nc", t, x, (150, 600), limit=0.05) > 0.02


def test_contact_height_needs_its_std_and_sharpens_the_estimate():
    par = dropper_parameters(n_spans=1)
    toy = CausalToy(par, model_grid(110.0), contact_height=True)
    rng = np.random.default_rng(3)
    truth = rng.uniform(-0.02, 0.02, len(par))
    x = toy.x
    rec = butter_lowpass(toy.raw_force(truth) + rng.normal(0, 2.0, x.size), DT)
    h = toy.height(truth) + rng.normal(0, 1e-3, x.size)
    with pytest.raises(UserError, match="contact_height: needs its std"):
        RecordObservation(
            "ref", x, x, rec, (10, 100), SPEED, DT, 2.0, butter_lowpass, contact_height=h
        )
    without = RecordObservation("ref", x, x, rec, (10, 100), SPEED, DT, 2.0, butter_lowpass)
    with_h = RecordObservation(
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
    assert [b.name for b in with_h.blocks] == ["force:ref", "contact_height:ref"]
    r0 = identify_gn(
        GNProblem(par, ObservationSet([without])), SerialEvaluator(toy), config=toy_config()
    )
    r1 = identify_gn(
        GNProblem(par, ObservationSet([with_h])), SerialEvaluator(toy), config=toy_config()
    )
    n = len(par)
    assert np.all(r1.std[:n] < r0.std[:n])
    assert r1.fit.chi2_per_nu[1] == pytest.approx(1.0, abs=0.35)
