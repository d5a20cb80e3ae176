"""The global parameters in ``identify.nc``: the calibrated values and the linearised bias.

The optimiser's vector holds the geometry (m) and the relative deviations of the calibrated
global parameters (1). The file keeps the geometry on ``parameter`` and gives each calibrated
value its own row on ``calibrated``, in its own units (``calibrated_units``): ``global_estimate``,
``global_posterior_std``, ``global_prior_value`` (the case's), ``global_prior_std``,
``global_lower_bound``, ``global_upper_bound``, ``global_identifiability`` and, for a synthetic
record that states its case values, ``global_true_value`` and ``global_error``. The bias of the
geometry per prior std of each uncalibrated global parameter is ``linearised_bias``
(``parameter``, ``global_parameter``; m per prior std).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from problem.calibration import GlobalParameter, global_units

__all__ = ["add_bias", "split_globals"]


def split_globals(ds: xr.Dataset, calibrated: tuple[GlobalParameter, ...]) -> xr.Dataset:
    """``ds`` (a :func:`inverse.gn.dataset.gn_dataset` whose last ``len(calibrated)``
    parameters are the calibrated relative deviations) with those rows moved to ``calibrated``
    in physical units."""
    k = len(calibrated)
    if not k:
        return ds
    n = ds.sizes["parameter"] - k
    r = ds.estimate.values[n:]
    value = np.array([g.value for g in calibrated])
    see = {"units": "see calibrated_units"}
    data = {
        "global_estimate": (value * (1.0 + r), {**see, "long_name": "calibrated value"}),
        "global_posterior_std": (value * ds.posterior_std.values[n:], see),
        "global_prior_value": (value, {**see, "long_name": "the case's value (prior mean)"}),
        "global_prior_std": (value * ds.prior_std.values[n:], see),
        "global_lower_bound": (value * (1.0 + ds.lower_bound.values[n:]), see),
        "global_upper_bound": (value * (1.0 + ds.upper_bound.values[n:]), see),
        "global_relative_estimate": (r, {"units": "1", "long_name": "estimate / prior - 1"}),
        "global_identifiability": (
            ds.identifiability.values[n:],
            {"units": "1", "long_name": "1 - var_post / var_prior"},
        ),
    }
    if "true_value" in ds:
        t = value * (1.0 + ds.true_value.values[n:])
        data["global_true_value"] = (t, {**see, "long_name": "the record's value"})
        data["global_error"] = (value * (1.0 + r) - t, see)
    out = ds.isel(parameter=slice(0, n), parameter_b=slice(0, n))
    out = out.assign_coords(
        calibrated=[g.name for g in calibrated],
        calibrated_units=("calibrated", [global_units(g.name) for g in calibrated]),
    )
    for name, (values, attrs) in data.items():
        out[name] = ("calibrated", np.asarray(values, dtype=float), attrs)
    return out


def add_bias(ds: xr.Dataset, biased: tuple[GlobalParameter, ...], bias: np.ndarray) -> None:
    """Add ``linearised_bias`` ((n_parameter, k), m per prior std) of the ``biased`` global
    parameters, their case values and relative prior std, to ``ds`` in place."""
    ds.coords["global_parameter"] = [g.name for g in biased]
    ds.coords["global_parameter_units"] = (
        "global_parameter", [global_units(g.name) for g in biased],
    )  # fmt: skip
    ds["linearised_bias"] = (
        ("parameter", "global_parameter"), np.asarray(bias, dtype=float),
        {"units": "m", "long_name": "shift of the estimate when the case's value lies one prior "
                                    "std above the record's: -(J^T J + prior)^-1 J^T dr/dp"},
    )  # fmt: skip
    ds["global_parameter_value"] = (
        "global_parameter", np.array([g.value for g in biased]),
        {"units": "see global_parameter_units", "long_name": "the case's value"},
    )  # fmt: skip
    ds["global_parameter_rel_std"] = (
        "global_parameter", np.array([g.rel_std for g in biased]),
        {"units": "1", "long_name": "relative prior std"},
    )  # fmt: skip
