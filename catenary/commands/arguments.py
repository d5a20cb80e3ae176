"""Command-line values checked when they are read: a number's type and range (argparse types),
and whether the model and modal basis a command asks for fit this machine's memory."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable

import numpy as np

from common.errors import UserError
from fem.case_declarations import Range

__all__ = ["SPEED_RANGE", "ranged", "check_model_size", "model_size_estimate", "machine_memory"]

# measured on ca220-small (`catenary static` peak resident memory at element sizes 0.1 and
# 0.02 m, 37 596 and 187 686 DOFs: 381 and 740 MB): about 300 MB of libraries, 2.4 kB a DOF
BASE_BYTES = 300e6
BYTES_PER_DOF = 2.5e3
SPEED_RANGE = "(0, 500]"  # km/h, as the case key simulation.speed_kmh
DOFS_PER_STATION = 15  # three wires, a 5-DOF node each (fem.model)


def ranged(range_text: str, unit: str = "", integer: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: the text read as a float (or an int) in ``range_text``
    (``"> 0"``, ``"(0, 10]"``, ``">= 1"``; the case-file syntax), else a one-line error that
    states the allowed range."""
    allowed = Range.parse(range_text)
    what = "an integer" if integer else "a number"
    suffix = f" {unit}" if unit else ""

    def read(text: str) -> float | int:
        try:
            x = int(text) if integer else float(text)
        except ValueError:
            x = None
        if x is None or not np.isfinite(x) or not allowed.contains(x):
            raise argparse.ArgumentTypeError(
                f"must be {what} {allowed.describe()}{suffix}, got {text!r}"
            )
        return x

    read.__name__ = "integer" if integer else "number"  # argparse's name for it in errors
    return read


def machine_memory() -> int:
    """Bytes of physical memory of this machine."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def model_size_estimate(case, element_size: float | None) -> tuple[int, float]:
    """(DOFs, bytes) of the model of ``case`` meshed at ``element_size`` m (case default),
    estimated from the stations the mesher would place, without building the mesh."""
    h = case.simulation.element_size if element_size is None else float(element_size)
    mast_x = np.asarray(case.mast_x, dtype=float)
    dropper_x = [mast_x[s] + np.asarray(sp.dropper_x, float) for s, sp in enumerate(case.spans)]
    key = np.unique(np.round(np.concatenate([mast_x, *dropper_x]), 9))
    stations = 1 + float(np.sum(np.maximum(1.0, np.ceil(np.diff(key) / h - 1e-9))))
    n_dof = int(DOFS_PER_STATION * stations)
    return n_dof, BASE_BYTES + BYTES_PER_DOF * n_dof


def check_model_size(case, element_size: float | None, n_modes: int | None = None) -> int:
    """Refuse a model (and a basis of ``n_modes`` full eigenvectors) that would not fit this
    machine's memory, or more modes than DOFs; returns the estimated DOFs."""
    n_dof, need = model_size_estimate(case, element_size)
    h = case.simulation.element_size if element_size is None else element_size
    if n_modes is not None:
        if n_modes > n_dof:
            raise UserError(
                f"--n-modes: must be <= the model's {n_dof} DOFs (element size {h:g} m), "
                f"got {n_modes}"
            )
        need += 8.0 * n_modes * n_dof  # the eigenvectors while they are computed
    have = machine_memory()
    if need > have:
        basis = "" if n_modes is None else f" and {n_modes} modes"
        where = "--element-size" if element_size is not None else "simulation.element_size"
        raise UserError(
            f"{where} {h:g} m: the model of {case.name} ({n_dof} DOFs{basis}) needs about "
            f"{need / 1e9:.1f} GB, more than this machine's {have / 1e9:.1f} GB; use a larger "
            "element size" + ("" if n_modes is None else " or fewer modes")
        )
    return n_dof
