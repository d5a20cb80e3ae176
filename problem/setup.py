"""The shared part of every evaluation: case, model, design, nominal static state, modal basis.

:func:`build_setup` builds it collectively on a communicator (the CLI: spectrum slicing over all
ranks, filling the basis cache); :func:`shared_setup` builds it once per process on
``COMM_SELF`` (forwards on MPI workers, which then load the basis from the cache).
"""

from __future__ import annotations

import functools
import hashlib
import json
import sys
from dataclasses import dataclass

import numpy as np

from fem.case import Case, case_values, load_case
from fem.deviations import Deviations
from fem.errors import UserError
from fem.model import Model, discretize
from fem.static import Design, StaticState, form_find, solve_static
from inverse.layout import ParameterLayout
from problem.parameters import layout_for, read_parameters, to_deviations
from problem.record_header import RecordHeader
from problem.spec import ForwardSpec

__all__ = ["ForwardSetup", "build_setup", "init_petsc", "shared_setup"]


@dataclass(frozen=True, eq=False)
class ForwardSetup:
    """What every evaluation shares: model, design, modal basis and the full parameter layout."""

    spec: ForwardSpec
    case: Case
    model: Model
    design: Design
    nominal: StaticState
    basis: object  # fem.modal_basis.ModalBasis
    layout_full: ParameterLayout

    @property
    def n_modes(self) -> int | None:
        """Modes the dynamics use (None = all of the basis)."""
        return self.spec.n_modes

    @property
    def fingerprint(self) -> str:
        """Identifies the discretisation, basis and restart revision (for journals)."""
        from fem.restart import RESTART_REVISION

        h = hashlib.sha256(self.model.fingerprint().encode())
        h.update(f"restart{RESTART_REVISION}".encode())
        h.update(str(getattr(self.basis, "fingerprint", "")).encode())
        h.update(str(self.spec.n_modes).encode())
        return h.hexdigest()[:32]

    def basis_mismatch(self, header: RecordHeader) -> str | None:
        """Why a synthetic record was simulated with another modal basis than this setup's
        (its ``n_modes`` / ``basis_fingerprint`` attributes), or None (the same, or a measured
        record without them). Then chi2/nu measures the modal truncation, not the geometry."""
        attrs = header.attrs
        used = self.spec.n_modes or int(getattr(self.basis, "n_modes", 0))
        theirs = str(attrs.get("basis_fingerprint", ""))
        mine = str(getattr(self.basis, "fingerprint", ""))
        n = int(attrs.get("n_modes", used))
        if (not theirs or theirs == mine) and n == used:
            return None
        return (
            f"{header.path}: simulated with {n} modes (basis {theirs[:12] or '?'}), this run uses "
            f"{used} (basis {mine[:12]}): for a synthetic record give the --f-max / --n-modes "
            "it was made with, else the misfit measures the modal truncation, not the geometry"
        )

    def case_mismatch(self, header: RecordHeader) -> str | None:
        """The case values a synthetic record was made with that differ from this setup's case
        (its ``case_values`` attribute; the name and the speed, which a record may have of its
        own, left out), as one line, or None (the same, or a record without them)."""
        stated = header.attrs.get("case_values")
        if not stated:
            return None
        try:
            theirs = json.loads(str(stated))
        except ValueError:
            return None
        mine = case_values(self.case)
        skip = {"name", "simulation.speed_kmh"}
        keys = sorted(k for k in set(theirs) | set(mine) if k not in skip
                      and theirs.get(k) != mine.get(k))  # fmt: skip
        if not keys:
            return None
        shown = "; ".join(f"{k}: {theirs.get(k)!r} there, {mine.get(k)!r} here" for k in keys[:6])
        more = f" (and {len(keys) - 6} more)" if len(keys) > 6 else ""
        return (
            f"{header.path}: made with other case values than this run's: {shown}{more}; the "
            "misfit then measures these differences as well as the geometry"
        )

    def deviations(self, theta_full: np.ndarray) -> Deviations:
        """FE deviations of a vector of the full layout (m)."""
        return to_deviations(self.case, self.layout_full, theta_full)

    def geometry(self, path: str | None) -> np.ndarray:
        """Full-layout vector of a geometry file (.nc/.toml), zeros for None (m)."""
        if path is None:
            return self.layout_full.zeros()
        return read_parameters(path, self.layout_full)

    def static_state(
        self, theta_full: np.ndarray, comm, start: StaticState | None = None
    ) -> StaticState:
        """As-built static state of a full-layout vector. Full Newton starts from the design,
        or from ``start``'s displacement (an incumbent's state, solved itself from the design:
        the answer then depends only on the design, the deviations and ``start``, equal to the
        design start within the Newton tolerance, ~1e-13 m)."""
        u0 = None if start is None else start.u
        return solve_static(self.model, self.design, self.deviations(theta_full), comm, u0=u0)


def init_petsc(options: tuple[str, ...] | list[str], comm) -> None:
    """Initialise PETSc on ``comm`` with ``options`` unless it is initialised already.

    PETSc's initialisation is collective on its communicator. A worker rank builds its forward
    when rank 0 asks it to, not together with the other ranks, so it initialises on COMM_SELF
    (a COMM_WORLD initialisation there would wait for ranks that never join).
    """
    if "petsc4py.PETSc" in sys.modules:
        return
    import petsc4py

    petsc4py.init([sys.argv[0], *options], comm=comm)


def _load_basis_file(model: Model, path: str):
    from fem.modal_basis import load_basis

    try:
        basis = load_basis(path)
    except ValueError as e:
        raise UserError(str(e)) from None
    if not np.array_equal(basis.dof, model.dynamic_dofs()):
        raise UserError(
            f"{path}: dof: the basis was extracted for another case or element size "
            f"({len(basis.dof)} rows, this model needs {len(model.dynamic_dofs())})"
        )
    return basis


def build_setup(spec: ForwardSpec, comm) -> ForwardSetup:
    """Case, model, design, nominal static state and modal basis, collectively on ``comm``."""
    from fem.modal_basis import compute_modal_basis

    init_petsc(spec.petsc_options, comm)
    case = load_case(spec.case)
    model = discretize(case, spec.element_size)
    design = form_find(model, comm, cache_dir=spec.cache_dir)
    nominal = solve_static(model, design, None, comm)
    if spec.modes_file:
        basis = _load_basis_file(model, spec.modes_file)
    else:
        basis = compute_modal_basis(
            model, nominal, comm, cache_dir=spec.cache_dir, **spec.mode_request
        )
    return ForwardSetup(spec, case, model, design, nominal, basis, layout_for(case))


@functools.cache
def _shared(spec: ForwardSpec) -> ForwardSetup:
    from mpi4py import MPI

    return build_setup(spec, MPI.COMM_SELF)


def shared_setup(spec: ForwardSpec) -> ForwardSetup:
    """:func:`build_setup` on COMM_SELF, once per process and model spec."""
    from mpi4py import MPI

    init_petsc(spec.petsc_options, MPI.COMM_SELF)
    return _shared(spec.model_key)
