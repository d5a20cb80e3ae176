"""The identification parameters of a catenary case, and how they enter the FE model.

:func:`layout_for` builds the :class:`inverse.layout.ParameterLayout` of a
:class:`fem.case.Case`; :func:`to_deviations` maps a vector of a layout onto the
:class:`fem.deviations.Deviations` the static solve consumes. Also the paper's Table 3, the
seeded as-built reference draw, and the parameter files (``.nc``/``.toml``).

Order of a layout: droppers sorted by (span, position, wire), then masts by (mast, H_mw, H_sa,
Y_sa). The full layout has all droppers of all spans and the three mast parameters at every
intermediate mast 2..n_masts-1 (end masts are anchors). The identified layout (paper) has the
droppers of spans ``identified_spans[0]..identified_spans[1]`` and the masts of the same numbers:
176 + 11 + 22 = 209 parameters for CA-220.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import numpy as np

from common.errors import UserError
from fem.case import Case
from fem.deviations import Deviations
from inverse.layout import (
    DROPPER_BOUND,
    MAST_BOUND,
    MAST_KINDS,
    Parameter,
    ParameterLayout,
    dropper_name,
    mast_name,
)

__all__ = [
    "DROPPER_DRAWS",
    "TABLE3_MM",
    "as_built_reference",
    "dropper_keys",
    "layout_for",
    "read_parameters",
    "to_deviations",
    "write_parameters",
]

# Paper, Table 3: deviation of the bracket positions (mm) at masts 7..17 and 19.
TABLE3_MM: dict[str, dict[int, float]] = {
    kind: dict(zip((7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 19), values, strict=True))
    for kind, values in (
        ("H_mw", (-13, 14, 14, 11, 0, 2, 9, -2, -1, 19, 14, 0)),
        ("H_sa", (-50, 34, -50, 50, 50, 21, 50, -8, 8, 12, 49, 9)),
        ("Y_sa", (50, 2, -49, -50, 43, -3, 39, -16, -44, -42, 6, 28)),
    )
}


def dropper_keys(case: Case) -> tuple[tuple[int, int, int], ...]:
    """(span, position, wire) of every dropper of ``case``, in the order of
    :attr:`fem.deviations.Deviations.dropper` (and of the mesh's droppers)."""
    return tuple(
        (s, p, w)
        for s, span in enumerate(case.spans, start=1)
        for p in range(1, len(span.dropper_x) + 1)
        for w in (1, 2)
    )


def to_deviations(case: Case, layout: ParameterLayout, theta: np.ndarray) -> Deviations:
    """Case-wide :class:`Deviations` from a vector of ``layout`` (absent parameters = 0, m)."""
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (len(layout),):
        raise ValueError(f"theta has shape {theta.shape}, layout needs ({len(layout)},)")
    keys = dropper_keys(case)
    dkey = {k: i for i, k in enumerate(keys)}
    dropper = np.zeros(len(keys))
    mast = {k: np.zeros(case.n_masts) for k in MAST_KINDS}
    for p, v in zip(layout.parameters, theta, strict=True):
        if p.kind == "L_d":
            dropper[dkey[(p.span, p.position, p.wire)]] = v
        else:
            mast[p.kind][p.mast - 1] = v
    for a in (dropper, *mast.values()):
        a.setflags(write=False)
    return Deviations(dropper, mast["H_mw"], mast["H_sa"], mast["Y_sa"])


def layout_for(case: Case, identified_only: bool = False) -> ParameterLayout:
    """Parameter layout of a case: all parameters, or only those the paper identifies.

    Parameters
    ----------
    case : the catenary case (spans with ``dropper_x``, ``identified_spans``).
    identified_only : if True, droppers of spans ``identified_spans[0]..[1]`` and the mast
        parameters of masts with the same numbers (end masts excluded); else all droppers and
        all intermediate masts 2..n_masts-1.
    """
    mast_x = np.asarray(case.mast_x, dtype=float)
    n_masts = case.n_masts
    if identified_only:
        s0, s1 = case.identified_spans
        spans = range(max(1, s0), min(case.n_spans, s1) + 1)
        masts = [m for m in range(s0, s1 + 1) if 2 <= m <= n_masts - 1]
    else:
        spans = range(1, case.n_spans + 1)
        masts = list(range(2, n_masts))
    params = []
    for s in spans:
        for p, dx in enumerate(case.spans[s - 1].dropper_x, start=1):
            for w in (1, 2):
                params.append(
                    Parameter(
                        dropper_name(s, p, w),
                        "L_d",
                        -DROPPER_BOUND,
                        DROPPER_BOUND,
                        float(mast_x[s - 1] + dx),
                        span=s,
                        position=p,
                        wire=w,
                    )
                )
    for m in masts:
        for kind in MAST_KINDS:
            params.append(
                Parameter(
                    mast_name(kind, m), kind, -MAST_BOUND, MAST_BOUND, float(mast_x[m - 1]), mast=m
                )
            )
    return ParameterLayout(tuple(params), tuple(float(v) for v in mast_x), case.name)


DROPPER_DRAWS = ("independent", "paired")


def as_built_reference(
    case: Case,
    seed: int,
    layout: ParameterLayout | None = None,
    dropper_spans: str = "identified",
    dropper_draw: str = "independent",
) -> np.ndarray:
    """The paper's as-built reference geometry as a vector of ``layout`` (default: full layout).

    Table 3 bracket deviations at the masts that exist in the case (and in the layout), plus
    dropper length deviations drawn uniformly in +-25 mm with ``numpy.random.default_rng(seed)``
    for the droppers of the identified spans (``dropper_spans='identified'``) or of all spans
    (``'all'``), drawn in the full layout's dropper order so the draw does not depend on
    ``layout``. ``dropper_draw='independent'``: one draw per dropper (each wire its own);
    ``'paired'``: one draw per dropper position, shared by the two wires' droppers there (the
    pair's two droppers keep equal lengths; this gives a contact-force scatter close to the
    paper's 23.7 N, independent draws about twice that: ``studies/identifiability.py``).
    """
    full = layout_for(case)
    theta = full.zeros()
    rng = np.random.default_rng(seed)
    if dropper_spans == "identified":
        s0, s1 = case.identified_spans
    elif dropper_spans == "all":
        s0, s1 = 1, case.n_spans
    else:
        raise ValueError("dropper_spans must be 'identified' or 'all'")
    if dropper_draw not in DROPPER_DRAWS:
        raise UserError(f"dropper_draw: must be one of {DROPPER_DRAWS}, got {dropper_draw!r}")
    keys = dropper_keys(case)
    draws = rng.uniform(-DROPPER_BOUND, DROPPER_BOUND, size=len(keys))
    first_of_position: dict[tuple[int, int], int] = {}
    for i, (s, p, w) in enumerate(keys):
        j = first_of_position.setdefault((s, p), i) if dropper_draw == "paired" else i
        if s0 <= s <= s1:
            theta[full.index(dropper_name(s, p, w))] = draws[j]
    for kind, table in TABLE3_MM.items():
        for m, mm in table.items():
            name = mast_name(kind, m)
            if name in full:
                theta[full.index(name)] = mm * 1e-3
    if layout is None:
        return theta
    return full.restrict(layout, theta)


# -- files ------------------------------------------------------------------------------------
def write_parameters(path: str | os.PathLike, layout: ParameterLayout, theta: np.ndarray) -> None:
    """Write a parameter vector to ``.nc`` (xarray, dim ``parameter``) or ``.toml`` (m)."""
    import xarray as xr

    path = Path(path)
    theta = np.asarray(theta, dtype=float)
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix == ".toml":
        lines = [
            f"# geometry deviations of case {layout.case_name!r} (m)",
            'units = "m"',
            "",
            "[parameters]",
        ]
        lines += [f'"{n}" = {float(v)!r}' for n, v in zip(layout.names, theta, strict=True)]
        tmp.write_text("\n".join(lines) + "\n")
    else:
        ds = xr.Dataset(
            {
                "value": ("parameter", theta, {"units": "m", "long_name": "deviation"}),
                "lower": ("parameter", layout.lower, {"units": "m"}),
                "upper": ("parameter", layout.upper, {"units": "m"}),
                "group": ("parameter", np.array([p.group for p in layout.parameters])),
                "x": ("parameter", layout.x, {"units": "m", "long_name": "position on track"}),
            },
            coords={"parameter": np.array(layout.names)},
            attrs={"case": layout.case_name, "Conventions": "CF-1.8"},
        )
        ds.to_netcdf(tmp)
    os.replace(tmp, path)


def read_parameters(
    path: str | os.PathLike, layout: ParameterLayout, base: np.ndarray | None = None
) -> np.ndarray:
    """Read a parameter file (``.nc`` or ``.toml``) into a vector of ``layout`` (m).

    Parameters absent from the file keep ``base`` (default zero). Unknown names, non-metre
    units or values outside the bounds raise UserError naming the file and the parameter.
    """
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: parameter file not found")
    if path.suffix == ".toml":
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as e:
            raise UserError(f"{path}: not valid TOML: {e}") from None
        units = data.get("units", "m")
        table = data.get("parameters")
        if not isinstance(table, dict):
            raise UserError(f"{path}: parameters: missing table [parameters] of name = value (m)")
        values = {}
        for k, v in table.items():
            if not isinstance(v, int | float) or isinstance(v, bool):
                raise UserError(f"{path}: parameters.{k}: must be a number (m), got {v!r}")
            values[k] = float(v)
    else:
        import xarray as xr

        try:
            with xr.open_dataset(path) as ds:
                if "value" not in ds or "parameter" not in ds.coords:
                    raise UserError(
                        f"{path}: needs variable 'value' with coordinate 'parameter' (names)"
                    )
                units = ds["value"].attrs.get("units", "m")
                names = [str(n) for n in ds["parameter"].values]
                values = dict(zip(names, ds["value"].values.astype(float), strict=True))
        except (OSError, ValueError) as e:
            raise UserError(f"{path}: cannot read as netCDF: {e}") from None
    if units != "m":
        raise UserError(f"{path}: units: must be 'm', got {units!r}")
    theta = layout.zeros() if base is None else np.array(base, dtype=float, copy=True)
    for name, v in values.items():
        if name not in layout:
            raise UserError(
                f"{path}: {name}: unknown parameter for case {layout.case_name!r} "
                f"(names look like L_d.s08.p3.w1, H_mw.m08, H_sa.m08, Y_sa.m08)"
            )
        p = layout[name]
        if not (np.isfinite(v) and p.lower - 1e-12 <= v <= p.upper + 1e-12):
            raise UserError(
                f"{path}: {name}: value {v:.6g} m outside the bounds [{p.lower:g}, {p.upper:g}] m"
            )
        theta[layout.index(name)] = v
    return theta
