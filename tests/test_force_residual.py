"""The filtered-force residual: noise through the real filter shape, chi2/nu on pure noise."""

from __future__ import annotations

import numpy as np
import pytest

from common.errors import UserError
from inverse.evaluator import SerialEvaluator
from inverse.force_residual import check_records_cover, filter_noise, force_block, nyquist_step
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


def test_nyquist_spacing_at_192_kmh_and_20_hz():
    step = nyquist_step(SPEED, DT, 20.0)
    assert step == 12  # 25 ms / 2 ms, rounded
    assert step * DT * SPEED == pytest.approx(1.28)
    assert nyquist_step(SPEED, 1e-3, 20.0) * 1e-3 * SPEED == pytest.approx(1.3333, rel=1e-3)


def test_filtered_noise_std_and_correlation_at_the_data_points():
    noise = filter_noise(butter_lowpass, DT)
    step = nyquist_step(SPEED, DT, 20.0)
    rng = np.random.default_rng(0)
    e = butter_lowpass(rng.normal(0.0, 2.0, 400_000), DT)[1000:-1000:step]
    predicted = 2.0 * np.sqrt(noise.acf[0])
    assert np.std(e) == pytest.approx(predicted, rel=0.01)
    empirical_r1 = np.corrcoef(e[:-1], e[1:])[0, 1]
    assert empirical_r1 == pytest.approx(noise.correlation(step), abs=0.01)
    assert abs(noise.correlation(step)) > 0.05  # why the block whitens by default


@pytest.mark.parametrize("whiten", [True, False])
def test_pure_noise_reference_gives_chi2_per_nu_of_one(whiten):
    """Reference = the design's own force plus raw noise, through the 20 Hz filter."""
    par = dropper_parameters()
    x = model_grid(2500.0)
    toy = CausalToy(par, x)
    design = np.zeros(len(par))
    for seed in range(3):
        rng = np.random.default_rng(40 + seed)
        rec = butter_lowpass(toy.raw_force(design) + rng.normal(0.0, 2.0, x.size), DT)
        obs = RecordObservation(
            "ref", x, x, rec, (10.0, 2490.0), SPEED, DT, 2.0, butter_lowpass, whiten=whiten
        )
        res = identify_gn(
            GNProblem(par, ObservationSet([obs])), SerialEvaluator(toy), config=toy_config()
        )
        assert res.fit.n[0] > 1900
        assert res.fit.chi2_per_nu[0] == pytest.approx(1.0, abs=0.1)


def test_force_block_errors():
    x = model_grid(100.0)
    f = np.full(x.size, 150.0)
    with pytest.raises(UserError, match="force_std: must be > 0"):
        force_block("r.nc", x, f, (10, 90), DT, 0.0, 12)
    with pytest.raises(UserError, match=r"sector \[200, 300\) m holds no record sample"):
        force_block("r.nc", x, f, (200, 300), DT, 1.0, 12)
    f[500] = np.nan
    with pytest.raises(UserError, match="NaN inside the sector"):
        force_block("r.nc", x, f, (10, 90), DT, 1.0, 1)


def test_records_must_cover_the_identified_spans():
    check_records_cover({"a.nc": (0.0, 500.0)}, 100.0, 400.0)
    with pytest.raises(
        UserError, match=r"b.nc: sector \[150, 500\] m does not cover .* \[100, 400\]"
    ):
        check_records_cover({"a.nc": (0.0, 500.0), "b.nc": (150.0, 500.0)}, 100.0, 400.0)
