"""The result file of a BO identification: every evaluation and subproblem, best parameters."""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from common.version import software_version

__all__ = ["identify_dataset"]


def identify_dataset(
    res, run, reference, cfg, key, case_fp, theta0, initial_force, true_theta
) -> xr.Dataset:
    """The result file of an identification (``catenary_kind = identify``): every evaluation,
    every subproblem, the best and initial parameters and forces (N, m, s)."""

    lay = res.layout
    recs = run.records
    nv = max([len(r["values"]) for r in recs] + [1])
    vals = np.full((len(recs), nv), np.nan)
    vidx = np.full((len(recs), nv), -1, dtype=np.int32)
    for e, r in enumerate(recs):
        k = len(r["values"])
        vals[e, :k] = r["values"]
        vidx[e, :k] = [lay.index(n) for n in r["names"]]
    win = [run.sub_window[r["sub"]] for r in recs]
    subs = res.subproblems
    svidx = np.full((len(subs), nv), -1, dtype=np.int32)
    for j, s in enumerate(subs):
        svidx[j, : len(s.names)] = [lay.index(n) for n in s.names]
    N = {"units": "N"}
    S = {"units": "s"}
    M = {"units": "m"}
    data = {
        "evaluation_subproblem": (
            "evaluation",
            np.array([r["sub"] for r in recs], np.int32),
            {"long_name": "subproblem index (-1 initial, -2 final best)"},
        ),
        "evaluation_values": (
            ("evaluation", "variable"),
            vals,
            {"units": "m", "long_name": "values of the subproblem's variables (NaN padded)"},
        ),
        "evaluation_parameter_index": (
            ("evaluation", "variable"),
            vidx,
            {"long_name": "index along 'parameter' of each value (-1 padded)"},
        ),
        "evaluation_error": (
            "evaluation",
            np.array([r["errors"][w] for r, w in zip(recs, win, strict=True)]),
            {"units": "N", "long_name": "ErrorFc in the subproblem's window"},
        ),
        "evaluation_error_global": (
            "evaluation",
            np.array([r["errors"]["global"] for r in recs]),
            {"units": "N", "long_name": "ErrorFc over the analysis sector"},
        ),
        "evaluation_wall_time": ("evaluation", np.array([r["wall_time"] for r in recs]), S),
        "evaluation_restart_x": (
            "evaluation",
            np.array([np.nan if r["restart_x"] is None else r["restart_x"] for r in recs]),
            M,
        ),
        "evaluation_replayed": ("evaluation", np.array([r["replayed"] for r in recs], np.int8)),
        "subproblem_label": ("subproblem", np.array([s.label for s in subs], dtype=str)),
        "subproblem_variables": ("subproblem", np.array([",".join(s.names) for s in subs], str)),
        "subproblem_parameter_index": (("subproblem", "variable"), svidx),
        "subproblem_window": ("subproblem", np.array([s.window for s in subs], dtype=str)),
        "subproblem_error_before": ("subproblem", np.array([s.error_before for s in subs]), N),
        "subproblem_best_error": ("subproblem", np.array([s.best_error for s in subs]), N),
        "subproblem_global_error": (
            "subproblem",
            np.array([s.global_error_after for s in subs]),
            {"units": "N", "long_name": "global ErrorFc of the incumbent after the subproblem"},
        ),
        "subproblem_improved": ("subproblem", np.array([s.improved for s in subs], np.int8)),
        "subproblem_n_simulations": (
            "subproblem",
            np.array([s.n_simulations for s in subs], np.int32),
        ),
        "subproblem_time_ask_tell": ("subproblem", np.array([s.time_ask_tell for s in subs]), S),
        "subproblem_time_simulation": (
            "subproblem",
            np.array([s.time_simulation for s in subs]),
            S,
        ),
        "subproblem_first_evaluation": (
            "subproblem",
            np.array([s.first_evaluation for s in subs], np.int32),
        ),
        # the names of the Gauss-Newton result (inverse.gn.dataset): one script reads both
        "estimate": ("parameter", res.best_theta, {"units": "m", "long_name": "best geometry"}),
        "initial_value": ("parameter", theta0, {"units": "m"}),
        "lower_bound": ("parameter", lay.lower, M),
        "upper_bound": ("parameter", lay.upper, M),
        "parameter_x": ("parameter", lay.x, {"units": "m", "long_name": "position on track"}),
        "group": ("parameter", np.array([p.group for p in lay.parameters], dtype=str)),
        "reference_force": ("sample", reference.force, {"units": "N"}),
        "initial_force": ("sample", initial_force, {"units": "N"}),
        "best_force": ("sample", res.best_force, {"units": "N"}),
        "initial_error": ((), res.initial_error, N),
        "best_error": ((), res.best_error, N),
    }
    data["n_simulations"] = ((), np.int64(res.n_evaluations), {"units": "1"})
    if true_theta is not None:
        t = np.asarray(true_theta, float)
        data["true_value"] = ("parameter", t, {"units": "m"})
        data["error"] = ("parameter", res.best_theta - t, {"units": "m"})
    ds = xr.Dataset(
        data,
        coords={
            "parameter": np.array(lay.names, dtype=str),
            "x": ("sample", reference.x, {"units": "m", "long_name": "pantograph position"}),
        },
        attrs={
            "Conventions": "CF-1.8",
            "catenary_kind": "identify",
            "title": f"catenary geometry identification, algorithm {res.algorithm}",
            "algorithm": res.algorithm,
            "config": json.dumps(cfg.to_dict(), sort_keys=True),
            "software_version": software_version(),
            "case": lay.case_name,
            "case_fingerprint": case_fp,
            "reference_source": reference.source,
            "reference_fingerprint": reference.fingerprint,
            "sector_x0": reference.sector[0],
            "sector_x1": reference.sector[1],
            "speed": reference.speed,
            "run_key": key,
            "n_evaluations": res.n_evaluations,
            "n_simulated_this_run": res.n_simulated,
            "n_replayed": res.n_replayed,
            "time_ask_tell": res.time_ask_tell,
            "time_simulation": res.time_simulation,
        },
    )
    return ds
