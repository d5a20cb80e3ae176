"""Newton's method with a PETSc linear solver (distributed matrices, options with a prefix).

Every rank evaluates the (cheap) global residual and Jacobian in numpy; the linear solve runs
on distributed PETSc matrices. One loop, :func:`newton_solve`: full Newton, or modified Newton
reusing a factorised Jacobian (:class:`FactorisedJacobian`) for solves that start next to a
known solution. Defaults: ``preonly`` + LU with MUMPS; override from the command line, e.g.
``-static_ksp_type gmres -static_pc_type hypre``. On one rank with no PETSc option of the
prefix set, a symmetric positive definite Jacobian is factorised instead as a band matrix in a
bandwidth-reducing ordering (:class:`fem.banded_inverse.BandedCholesky`: ~10 ms against
~0.27 s for MUMPS on full ``ca220``, whose track-ordered half-bandwidth is about 30); an
indefinite one (form-finding's augmented system) goes to PETSc.

PETSc is imported when a solve starts, not when this module is imported: importing the model
must not initialise PETSc, because its initialisation is collective on the communicator the
entry point chooses (``problem.setup.init_petsc``; COMM_SELF on MPI workers).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from mpi4py import MPI

_DEBUG = False  # print Newton iterations (development aid)


class NewtonDivergedError(RuntimeError):
    """Newton's method did not reach the tolerance."""


@dataclass(frozen=True)
class NewtonReport:
    iterations: int
    residual_norm: float  # max |R| at the solution, in the residual's units
    history: tuple[float, ...]
    # Jacobians factorised after the given first one (-1: full Newton, one per iteration)
    factorisations: int = -1


_RCM_CACHE: dict = {}


def _use_banded(comm: MPI.Comm, prefix: str) -> bool:
    """Serial, and the user set no PETSc option with this prefix (solver choices are data)."""
    if comm.Get_size() != 1:
        return False
    from petsc4py import PETSc

    return not any(k.startswith(prefix) for k in PETSc.Options().getAll())


def _rcm(J: sp.csr_matrix) -> np.ndarray:
    """Reverse Cuthill-McKee ordering of J's pattern (cached per pattern)."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    h = hashlib.sha1(np.ascontiguousarray(J.indptr).tobytes())
    h.update(np.ascontiguousarray(J.indices).tobytes())
    key = (J.shape, h.hexdigest())
    if key not in _RCM_CACHE:
        if len(_RCM_CACHE) >= 8:
            _RCM_CACHE.pop(next(iter(_RCM_CACHE)))
        _RCM_CACHE[key] = np.asarray(reverse_cuthill_mckee(J, symmetric_mode=True), np.int64)
    return _RCM_CACHE[key]


def _banded_factor(J: sp.spmatrix, ordering: np.ndarray | None):
    """BandedCholesky of the symmetric J (ordering: bandwidth-reducing permutation, default
    reverse Cuthill-McKee), or None if J is not positive definite."""
    from fem.banded_inverse import banded_cholesky

    J = sp.csr_matrix(J)
    return banded_cholesky(J, _rcm(J) if ordering is None else ordering)


def _make_ksp(comm: MPI.Comm, prefix: str):
    from petsc4py import PETSc

    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    ksp.setFromOptions()
    return ksp


class FactorisedJacobian:
    """A Jacobian factorised once (PETSc KSP, options ``prefix``; banded Cholesky if
    ``symmetric``, module docstring) and reused for many solves.

    ``solve(r)`` returns ``J^-1 r`` (global array on every rank). Collective on ``comm``.
    """

    def __init__(
        self,
        J: sp.csr_matrix,
        comm: MPI.Comm,
        prefix: str = "static_",
        *,
        symmetric: bool = False,
        ordering: np.ndarray | None = None,
    ):
        self.comm = comm
        self.n_solves = 0
        banded = symmetric and _use_banded(comm, prefix)
        # tried for every Jacobian: a tangent that is indefinite far from the solution (slack
        # droppers at the start of an as-built solve) is positive definite near it
        self._banded = _banded_factor(J, ordering) if banded else None
        self._A = self._ksp = None
        if self._banded is None:  # not positive definite (or not serial): PETSc
            from fem.petsc_util import csr_to_petsc

            self._A = csr_to_petsc(J, comm)
            self._ksp = _make_ksp(comm, prefix)
            self._ksp.setOperators(self._A)
            self._ksp.setUp()  # factorise now, once

    def solve(self, r: np.ndarray) -> np.ndarray:
        self.n_solves += 1
        if self._banded is not None:
            return self._banded.solve(r)
        from fem.petsc_util import array_to_petsc, petsc_to_array

        b = array_to_petsc(np.asarray(r, dtype=float), self.comm)
        x = b.duplicate()
        self._ksp.solve(b, x)
        out = petsc_to_array(x)
        b.destroy()
        x.destroy()
        return out

    def destroy(self) -> None:
        """Free the PETSc objects now (collective), not when garbage collection gets to them."""
        for obj in (self._ksp, self._A):
            if obj is not None:
                obj.destroy()
        self._A = self._ksp = None
        self._banded = None


def newton_solve(
    residual: Callable[[np.ndarray], np.ndarray],
    jacobian: Callable[[np.ndarray], sp.csr_matrix],
    x0: np.ndarray,
    comm: MPI.Comm,
    *,
    first: FactorisedJacobian | None = None,
    prefix: str = "static_",
    atol: float = 1e-6,
    step_tol: float = 1e-12,
    max_it: int = 50,
    max_ratio: float = 0.25,
    max_step: float = 0.5,
    symmetric: bool = False,
    ordering: np.ndarray | None = None,
) -> tuple[np.ndarray, NewtonReport]:
    """Solve residual(x) = 0 from x0; converged when max|R| < atol, or when a step is below
    ``step_tol`` and max|R| below 1000 ``atol``.

    Steps are full Newton steps, scaled down only when an entry exceeds ``max_step`` (the
    stiff steady arms make residual-norm line searches stall; the limit keeps a poor start
    from jumping far). When to factorise is the one policy choice:

    - ``first`` None: full Newton, ``jacobian`` factorised at every iterate
      (``report.factorisations`` = -1);
    - ``first`` a :class:`FactorisedJacobian` (e.g. of a nearby solution): modified Newton,
      ``first`` kept while max|R| contracts by at least the factor ``max_ratio`` per step, and
      ``jacobian`` factorised at the new iterate after any step that does not
      (``report.factorisations`` counts these; ``first`` is left to its owner).

    ``symmetric``: the Jacobian is symmetric (a stiffness), so on one rank without PETSc options
    it is factorised as a band matrix (module docstring) in the bandwidth-reducing ``ordering``
    (new index -> unknown; default reverse Cuthill-McKee). The iterates depend only on the
    inputs (deterministic).
    """
    full = first is None
    x = np.array(x0, dtype=float)
    J, own = first, None  # own: the factorisation this loop made, freed on return
    n_fact = 0
    r = residual(x)
    history = [float(np.max(np.abs(r)))]

    def report(it: int) -> NewtonReport:
        return NewtonReport(it, history[-1], tuple(history), -1 if full else n_fact)

    try:
        for it in range(max_it):
            if history[-1] < atol:
                return x, report(it)
            if J is None:
                J = own = FactorisedJacobian(
                    jacobian(x), comm, prefix, symmetric=symmetric, ordering=ordering
                )
                n_fact += 1
            dx = J.solve(-r)
            step = min(1.0, max_step / max(float(np.max(np.abs(dx))), 1e-300))
            x = x + step * dx
            r = residual(x)
            history.append(float(np.max(np.abs(r))))
            if _DEBUG:
                print(it, history[-2], step, np.abs(dx).max(), np.argmax(np.abs(r)))
            if step * np.max(np.abs(dx)) < step_tol and history[-1] < 1e3 * atol:
                return x, report(it + 1)
            if full or not history[-1] <= max_ratio * history[-2]:
                if own is not None:
                    own.destroy()
                J = own = None  # factorise at the new iterate
        if history[-1] < atol:
            return x, report(max_it)
    finally:
        if own is not None:
            own.destroy()
    raise NewtonDivergedError(
        f"Newton did not converge in {max_it} iterations: max|R| history {history[-5:]}"
    )
