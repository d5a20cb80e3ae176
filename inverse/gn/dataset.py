"""The Gauss-Newton result as an ``xarray.Dataset`` with CF ``units`` on every variable.

Dimensions: ``parameter`` (and ``parameter_b`` for the covariance), ``nuisance``, ``block``
(residual blocks), ``direction`` (weakest directions), ``window``, ``pair`` (twin-wire pairs:
mean and difference of the two wires, with their std). Nuisances and blocks carry
their units in the coordinates ``nuisance_units`` and ``block_units``; each nuisance is also a
scalar variable ``nuisance_<kind>_<record>`` (and ``..._std``) with its own ``units``.
"""

from __future__ import annotations

import re

import numpy as np
import xarray as xr

from inverse.gn.parameters import pair_mean_and_difference
from inverse.gn.results import GNResult
from inverse.gn.state import GNProblem

__all__ = ["gn_dataset"]


def _var_name(name: str) -> str:
    return "nuisance_" + re.sub(r"[^A-Za-z0-9_]", "_", name)


def gn_dataset(
    result: GNResult,
    problem: GNProblem,
    truth: np.ndarray | None = None,
    attrs: dict | None = None,
) -> xr.Dataset:
    """Dataset of estimate, posterior, fit and counts; ``truth`` (m) adds the true values."""
    par = problem.parameters
    n = len(par)
    nuis = problem.observations.nuisances
    std = result.std
    m = {"units": "m"}
    one = {"units": "1"}
    k = result.weak.pattern.shape[0]
    data = {
        "estimate": ("parameter", result.theta, {**m, "long_name": "estimated deviation"}),
        "posterior_std": ("parameter", std[:n], {**m, "long_name": "Laplace posterior std"}),
        "prior_std": ("parameter", par.prior_std, m),
        "lower_bound": ("parameter", par.lower, m),
        "upper_bound": ("parameter", par.upper, m),
        "identifiability": (
            "parameter",
            result.identifiability[:n],
            {**one, "long_name": "1 - var_post / var_prior"},
        ),
        "at_bound": (
            "parameter",
            result.at_bound[:n].astype(np.int8),
            {
                **one,
                "flag_values": [0, 1],
                "flag_meanings": "inside at_bound",
                "comment": "Laplace intervals mean little at a bound",
            },
        ),
        "posterior_covariance": (
            ("parameter", "parameter_b"),
            result.covariance[:n, :n],
            {"units": "m2"},
        ),
        "weak_direction": (
            ("direction", "parameter"),
            result.weak.pattern,
            {**one, "long_name": "unit pattern of a weakest direction"},
        ),
        "weak_direction_posterior_std": ("direction", result.weak.posterior_std, m),
        "weak_direction_prior_fraction": (
            "direction",
            result.weak.prior_fraction,
            {**one, "long_name": "posterior / prior std"},
        ),
        "nuisance_estimate": ("nuisance", result.nuisance, {"units": "see nuisance_units"}),
        "nuisance_std": ("nuisance", std[n:], {"units": "see nuisance_units"}),
        "nuisance_identifiability": ("nuisance", result.identifiability[n:], one),
        "chi2": ("block", result.fit.chi2, one),
        "nu": ("block", result.fit.nu, {**one, "long_name": "effective degrees of freedom"}),
        "chi2_per_nu": ("block", result.fit.chi2_per_nu, one),
        "residual_rms": ("block", result.fit.rms, {"units": "see block_units"}),
        "n_data": ("block", result.fit.n.astype(np.int64), one),
        "window_first_span": ("window", [w.spans[0] for w in result.windows], one),
        "window_last_span": ("window", [w.spans[-1] for w in result.windows], one),
        "window_iterations": ("window", [w.iterations for w in result.windows], one),
        "window_accepted_fraction": ("window", [w.accepted_fraction for w in result.windows], one),
        "objective": ((), result.objective, {**one, "long_name": "chi2 + prior terms"}),
        "accepted_fraction": ((), result.accepted_fraction, one),
    }
    cv = result.curvature
    if cv is not None:  # the curvature along the weakest directions measured by full runs
        data["posterior_std"][2]["long_name"] = (
            "posterior std (Laplace, the whole Hessian of Phi measured)"
            if cv.method == "hessian"
            else "posterior std (Laplace, curvature along the weakest directions measured)"
        )
        gn_std = np.sqrt(np.diag(cv.covariance_gauss_newton))[:n]
        data["posterior_std_gauss_newton"] = (
            "parameter", gn_std, {**m, "long_name": "Laplace posterior std from J^T J alone"},
        )  # fmt: skip
        data["curvature_ratio"] = (
            "curvature_direction", cv.ratio,
            {**one, "long_name": "measured / Gauss-Newton curvature of Phi along a weakest "
                                 "direction (below 1: wider than J^T J says)"},
        )  # fmt: skip
        data["curvature_step"] = (
            "curvature_direction", cv.step, {**one, "long_name": "probe step, posterior std"},
        )  # fmt: skip
        data["curvature_min_eigenvalue"] = ((), cv.min_eigenvalue, {
            **one, "long_name": "lowest eigenvalue of the measured Hessian block of Phi (1 = "
                                "the prior's; negative: Phi not quadratic at the probe scale)",
        })  # fmt: skip
        data["curvature_prior_directions"] = ((), cv.prior_directions, {
            **one, "long_name": "directions in which the posterior is the prior (measured "
                                "curvature at most the prior's)",
        })  # fmt: skip
    for key, v in result.counts.to_dict().items():
        data[f"n_{key}"] = ((), v, one)
    for j, q in enumerate(nuis):
        data[_var_name(q.name)] = ((), result.nuisance[j], {"units": q.units})
        data[_var_name(q.name) + "_std"] = ((), std[n + j], {"units": q.units})
    pairs = np.array(par.pairs, dtype=int).reshape(-1, 2)
    if pairs.size:  # twin-wire pairs: mean (w1 + w2) / 2 and difference w1 - w2
        c = result.covariance
        i, j = pairs[:, 0], pairs[:, 1]
        var_mean = 0.25 * (c[i, i] + c[j, j] + 2 * c[i, j])
        var_diff = c[i, i] + c[j, j] - 2 * c[i, j]
        mean, diff = pair_mean_and_difference(result.theta, pairs)
        data["pair_mean"] = ("pair", mean, m)
        data["pair_mean_std"] = ("pair", np.sqrt(var_mean), m)
        data["pair_difference"] = ("pair", diff, m)
        data["pair_difference_std"] = ("pair", np.sqrt(var_diff), m)
        if truth is not None:
            mean_e, diff_e = pair_mean_and_difference(
                result.theta - np.asarray(truth, float), pairs
            )
            data["pair_mean_error"] = ("pair", mean_e, m)
            data["pair_difference_error"] = ("pair", diff_e, m)
    if truth is not None:
        t = np.asarray(truth, dtype=float)
        data["true_value"] = ("parameter", t, m)
        data["error"] = ("parameter", result.theta - t, m)
    coords = {
        "parameter": list(par.names),
        "parameter_b": list(par.names),
        "parameter_x": ("parameter", par.x, m),
        "parameter_span": ("parameter", par.span),
        "nuisance": [q.name for q in nuis],
        "nuisance_units": ("nuisance", [q.units for q in nuis]),
        "block": list(result.block_names),
        "block_units": ("block", list(result.block_units)),
        "direction": np.arange(k),
        "window": np.arange(len(result.windows)),
        "window_stage": ("window", [w.stage for w in result.windows]),
        "pair": [f"{par.names[i]}|{par.names[j]}" for i, j in pairs],
    }
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(
        {"kind": "identify", "algorithm": "GN", "stop_reason": result.stop_reason, **(attrs or {})}
    )
    return ds
