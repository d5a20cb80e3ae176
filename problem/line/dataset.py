"""The line dataset: per-section parameter results joined into one ``xarray.Dataset`` with a
``parameter`` dimension over all sections."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from problem.line.tiling import span_mast

__all__ = ["SectionResult", "line_dataset", "section_result_from_dataset"]


@dataclass(frozen=True)
class SectionResult:
    """Per-parameter results of one section (m). ``error`` (estimate − truth, where a truth is
    known) and ``posterior_std`` are optional; ``attrs`` holds scalars (``algorithm``,
    ``initial_error``, ``best_error`` in N, ``inputs_hash``)."""

    section: str
    names: tuple[str, ...]
    estimate: tuple[float, ...]
    error: tuple[float, ...] | None = None
    posterior_std: tuple[float, ...] | None = None
    attrs: Mapping[str, Any] = field(default_factory=dict)


def section_result_from_dataset(ds, section: str, inputs_hash: str = "") -> SectionResult:
    """A :class:`SectionResult` from an identification result dataset, BO or Gauss-Newton
    (``estimate``, optional ``error`` and ``posterior_std``; GN's chi2/nu of all data, BO's
    ErrorFc before and after, in the attributes)."""
    names = tuple(str(n) for n in ds["parameter"].values)
    attrs: dict[str, Any] = {"algorithm": str(ds.attrs.get("algorithm", ""))}
    est = tuple(float(v) for v in ds["estimate"].values)
    err = tuple(float(v) for v in ds["error"].values) if "error" in ds else None
    std = tuple(float(v) for v in ds["posterior_std"].values) if "posterior_std" in ds else None
    if ds.attrs.get("catenary_kind") == "identify-gn":
        attrs["chi2_per_nu"] = float(ds["chi2"].sum() / ds["nu"].sum())
    else:
        for key in ("initial_error", "best_error"):
            if key in ds:
                attrs[key] = float(ds[key])
    attrs["inputs_hash"] = inputs_hash
    return SectionResult(section, names, est, err, std, attrs)


def line_dataset(
    results: Sequence[SectionResult],
    span_offsets: Mapping[str, int] | None = None,
    failures: Mapping[str, str] | None = None,
):
    """One dataset for the line: a ``parameter`` dimension over all sections' parameters.

    Parameters
    ----------
    results
        Per-section results, in line order.
    span_offsets
        Line span = offset + section span (:func:`section_span_offsets`); gives the ``line_span``
        and ``line_mast`` coordinates (0 where the parameter has no span / mast).
    failures
        Sections without a result: name → error message (kept in the ``line_section`` table).

    Returns
    -------
    xarray.Dataset
        ``estimate``, ``error``, ``posterior_std`` (m, NaN where not given) on ``parameter``
        (``section:name``), coordinates ``section``, ``name``, ``kind``, ``span``, ``mast``
        (section numbering) and ``line_span``/``line_mast``; per-section ``section_status``,
        ``section_algorithm``, ``section_initial_error``/``section_best_error`` (N, BO),
        ``section_chi2_per_nu`` (GN), ``section_inputs_hash`` on ``line_section``.
    """
    import numpy as np
    import xarray as xr

    failures = dict(failures or {})
    rows: dict[str, list] = {k: [] for k in ("id", "section", "name", "kind", "span", "mast")}
    values: dict[str, list[float]] = {"estimate": [], "error": [], "posterior_std": []}
    seen = set()
    for r in results:
        if r.section in seen or r.section in failures:
            raise ValueError(f"section {r.section!r} given twice")
        seen.add(r.section)
        n = len(r.names)
        for key, arr in (("estimate", r.estimate), ("error", r.error), ("std", r.posterior_std)):
            if arr is not None and len(arr) != n:
                raise ValueError(f"section {r.section!r}: {key} has {len(arr)} values, not {n}")
        for i, name in enumerate(r.names):
            kind, span, mast = span_mast(name)
            for key, v in zip(
                ("id", "section", "name", "kind", "span", "mast"),
                (f"{r.section}:{name}", r.section, name, kind, span, mast),
                strict=True,
            ):
                rows[key].append(v)
            values["estimate"].append(float(r.estimate[i]))
            values["error"].append(math.nan if r.error is None else float(r.error[i]))
            values["posterior_std"].append(
                math.nan if r.posterior_std is None else float(r.posterior_std[i])
            )
    span = np.array(rows["span"], dtype=np.int32)
    mast = np.array(rows["mast"], dtype=np.int32)
    offsets = None
    if span_offsets is not None:
        offsets = np.array([span_offsets[s] for s in rows["section"]], dtype=np.int32)
    order = [r.section for r in results] + [s for s in failures]
    done = {r.section: r for r in results}

    def sec(key: str, default):
        return [done[s].attrs.get(key, default) if s in done else default for s in order]

    M = {"units": "m"}
    ds = xr.Dataset(
        {
            "estimate": ("parameter", np.array(values["estimate"]),
                         {**M, "long_name": "identified deviation from the design"}),
            "error": ("parameter", np.array(values["error"]),
                      {**M, "long_name": "estimate minus true deviation (synthetic references)"}),
            "posterior_std": ("parameter", np.array(values["posterior_std"]),
                              {**M, "long_name": "posterior standard deviation"}),
            "section_status": ("line_section", np.array(
                ["finished" if s in done else f"failed: {failures[s]}" for s in order], dtype=str)),
            "section_algorithm": ("line_section", np.array(sec("algorithm", ""), dtype=str)),
            "section_initial_error": ("line_section", np.array(sec("initial_error", np.nan), float),
                                      {"units": "N", "long_name": "ErrorFc at the design"}),
            "section_best_error": ("line_section", np.array(sec("best_error", np.nan), float),
                                   {"units": "N", "long_name": "ErrorFc of the estimate"}),
            "section_chi2_per_nu": ("line_section", np.array(sec("chi2_per_nu", np.nan), float),
                                    {"units": "1", "long_name": "GN: chi2/nu of all data"}),
            "section_inputs_hash": ("line_section", np.array(sec("inputs_hash", ""), dtype=str)),
        },
        coords={
            "parameter": np.array(rows["id"], dtype=str),
            "section": ("parameter", np.array(rows["section"], dtype=str)),
            "name": ("parameter", np.array(rows["name"], dtype=str)),
            "kind": ("parameter", np.array(rows["kind"], dtype=str)),
            "span": ("parameter", span, {"long_name": "span of the section (0: mast parameter)"}),
            "mast": ("parameter", mast, {"long_name": "mast of the section (0: dropper)"}),
            "line_section": np.array(order, dtype=str),
        },
        attrs={"Conventions": "CF-1.8", "catenary_kind": "line",
               "title": "catenary geometry identification of a line of sections"},
    )  # fmt: skip
    if offsets is not None:
        ds = ds.assign_coords(
            line_span=("parameter", np.where(span > 0, span + offsets, 0).astype(np.int32),
                       {"long_name": "span along the line (0: mast parameter)"}),
            line_mast=("parameter", np.where(mast > 0, mast + offsets, 0).astype(np.int32),
                       {"long_name": "mast along the line (0: dropper)"}),
        )  # fmt: skip
    return ds
