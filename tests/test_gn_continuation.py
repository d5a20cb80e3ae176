"""Frequency continuation: a force record low-passed further, with its noise model."""

from __future__ import annotations

import numpy as np

import inverse.record_observation
from common.lowpass import lowpass
from inverse.evaluator import ForwardResult
from inverse.force_residual import filter_noise
from inverse.gn.continuation import low_passed_observations
from inverse.record_observation import RecordObservation
from inverse.residuals import ObservationSet
from tests.support.gn_toys import DT, SPEED, butter_lowpass, model_grid


def _filter_noise_once_per_response(monkeypatch) -> None:
    """Records rebuilt for each noise draw measure their filter's autocorrelation once per
    impulse response (the same filters every draw): the same bits, without the ~50 ms each."""
    seen = {}

    def once(filt, dt, n_buffer=8192):
        delta = np.zeros(n_buffer)
        delta[n_buffer // 2] = 1.0
        key = (np.asarray(filt(delta, dt), dtype=float).tobytes(), float(dt), n_buffer)
        if key not in seen:
            seen[key] = filter_noise(filt, dt, n_buffer)
        return seen[key]

    monkeypatch.setattr(inverse.record_observation, "filter_noise", once)


def test_low_passed_record_has_the_noise_of_the_composed_filter(monkeypatch):
    _filter_noise_once_per_response(monkeypatch)
    x = model_grid(160.0)
    clean = 140.0 + 20.0 * np.sin(x / 3.0) + 5.0 * np.sin(x / 0.4)
    rng = np.random.default_rng(3)

    def record(noise):
        return RecordObservation("r", x, x, butter_lowpass(clean + noise, DT), (10.0, 150.0),
                                 SPEED, DT, 2.0, butter_lowpass, estimate=())  # fmt: skip

    base = record(np.zeros(x.size))
    low = low_passed_observations(ObservationSet([base]), 5.0)
    n20, n5 = base.blocks[0].size, low.blocks[0].size
    assert 3.5 < n20 / n5 < 4.5  # data points at the 5 Hz Nyquist spacing
    sim = ForwardResult(butter_lowpass(clean, DT), 1e-9, {})
    chi2 = []
    for _ in range(100):
        o = low_passed_observations(ObservationSet([record(rng.normal(0, 2.0, x.size))]), 5.0)
        r = o.residual(sim, np.zeros(0))
        chi2.append(r @ r)
    # E[chi2] = n for the right noise model; the 100-draw mean has std sqrt(2 n / 100)
    assert abs(np.mean(chi2) - n5) < 4 * np.sqrt(2 * n5 / 100)
    # the simulated force goes through the same band: the noise-free residual is zero
    assert np.max(np.abs(low.residual(sim, np.zeros(0)))) < 1e-9
    # and a 5 Hz band removes the 0.4 m ripple (about 37 Hz at SPEED) from the data
    d = low.observations[0].predict(sim, np.zeros(0))
    smooth = lowpass(butter_lowpass(clean, DT), DT, 5.0)
    np.testing.assert_allclose(d, np.interp(low.blocks[0].x, x, smooth), atol=1e-9)
