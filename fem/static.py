"""Static equilibrium: form-finding of the as-designed catenary and as-built static solves.

``form_find`` computes the nominal (unstressed) dropper lengths and the steady-arm hinge
heights such that, under gravity and the wire tensions, the contact wires sit at
``contact_height`` at the steady arms and at the presag profile at every dropper. It solves
equilibrium and these targets together by Newton's method on the augmented system
``[u, L0, h]``. ``solve_static`` then solves the as-built catenary: nominal design plus
deviations of dropper lengths (L_d) and bracket positions (H_mw, H_sa, Y_sa).
"""

from __future__ import annotations

import hashlib
import os
import warnings
import weakref
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from mpi4py import MPI

from fem.assembly import BarState, _bar_dofs, bar_state, residual, tangent
from fem.deviations import Deviations
from fem.model import UZ, Model
from fem.newton import (
    FactorisedJacobian,
    NewtonReport,
    newton_solve,
)


def zero_deviations(model: Model) -> Deviations:
    """All deviations zero: the as-designed catenary."""
    return Deviations.zeros(model)


@dataclass(frozen=True, eq=False)
class Design:
    """The as-designed catenary found by form-finding."""

    dropper_length: np.ndarray  # (n_d,) nominal unstressed dropper lengths, m
    hinge_offset: np.ndarray  # (n_sa,) vertical ground offset of each hinge support, m
    u: np.ndarray  # (n_dof,) static displacement of the design, m
    report: NewtonReport
    # what determines it (form-finding of this discretisation), independent of the ranks and
    # of rounding: identifies the modal basis of its static states (fem.modal_basis)
    provenance: str = ""


@dataclass(frozen=True, eq=False)
class StaticState:
    """A static equilibrium (as-built or as-designed)."""

    u: np.ndarray  # (n_dof,) displacement from the reference, m
    dropper_length: np.ndarray  # (n_d,) unstressed lengths, m
    spring_offset: np.ndarray  # (n_springs,) ground offsets of the cantilever springs, m
    deviations: Deviations
    bars: BarState
    report: NewtonReport
    provenance: str = ""  # design provenance + exact deviations ("" if the design has none)

    @property
    def dropper_tension(self) -> np.ndarray:
        """(n_d,) N, positive in tension."""
        return self.bars.dropper["N"]

    @property
    def dropper_elongation(self) -> np.ndarray:
        """(n_d,) current length minus unstressed length, m."""
        return self.bars.dropper["elongation"]

    @property
    def dropper_direction(self) -> np.ndarray:
        """(n_d, 3) unit vector from the messenger end to the contact-wire end."""
        return self.bars.dropper["n"]

    @property
    def dropper_stiffness(self) -> np.ndarray:
        """(n_d,) tensile stiffness EA / L0, N/m."""
        return self.bars.dropper["k_axial"] / np.where(self.bars.dropper["elongation"] >= 0, 1, 1)

    @property
    def steady_arm_force(self) -> np.ndarray:
        """(n_sa,) axial force of the steady arms, N (tension positive)."""
        return self.bars.steady_arm["N"]

    @property
    def steady_arm_direction(self) -> np.ndarray:
        """(n_sa, 3) unit vector hinge -> contact wire."""
        return self.bars.steady_arm["n"]


def spring_offsets(model: Model, design_hinge_offset: np.ndarray, dev: Deviations) -> np.ndarray:
    """Ground offsets (m) of every cantilever spring for a design and deviations."""
    s = model.springs
    mast = s.mast - 1
    delta = np.zeros(len(s.dof))
    delta = np.where(s.kind == 0, dev.h_mw[mast], delta)
    delta = np.where(s.kind == 3, dev.y_sa[mast], delta)
    hz = dev.h_sa[mast] + design_hinge_offset[np.maximum(s.steady_arm, 0)]
    return np.where(s.kind == 4, hz, delta)


def _initial_guess(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Parabolic messenger sag and contact wire at its targets; droppers just stretched."""
    case, mesh = model.case, model.mesh
    u = np.zeros(model.n_dof)
    q = (case.messenger.mass_per_length + 2 * case.contact.mass_per_length) * case.gravity
    sx = mesh.station_x
    s_idx = np.clip(np.searchsorted(mesh.mast_x, sx, side="right") - 1, 0, case.n_spans - 1)
    L = mesh.mast_x[s_idx + 1] - mesh.mast_x[s_idx]
    xi = (sx - mesh.mast_x[s_idx]) / L
    sag = q * L**2 / (2 * case.messenger.tension) * xi * (1 - xi)
    has_droppers = np.array([len(sp_.dropper_x) > 0 for sp_ in case.spans])[s_idx]
    mw_dofs = model.dof[mesh.wire_nodes[0], UZ]
    ok = mw_dofs >= 0
    u[mw_dofs[ok]] = -np.where(has_droppers, sag, 0.0)[ok]
    cw_nodes = mesh.droppers[:, 1]
    u[model.dof[cw_nodes, UZ]] = mesh.presag_target - mesh.xyz[cw_nodes, 2]
    x = model.positions(u)
    L0 = np.linalg.norm(x[mesh.droppers[:, 1]] - x[mesh.droppers[:, 0]], axis=1) - 2e-5
    return u, L0


def design_constraints(model: Model) -> tuple[sp.csr_matrix, np.ndarray]:
    """Linear design conditions ``C u = b`` on contact-wire heights, one per dropper.

    - at every steady arm the contact wire is at ``contact_height``;
    - the two droppers next to an intermediate mast (last of one span, first of the next)
      hold the wire at the same height;
    - the inner droppers of a span follow the presag parabola (mid-span depth
      ``presag_ratio * span length``) below the chord between the span's first and last
      droppers. A boundary dropper next to an end mast gets the absolute parabola target.
    """
    case, mesh = model.case, model.mesh
    zdof = model.dof[:, UZ]
    rows: list[dict[int, float]] = []
    rhs: list[float] = []
    for _h, reg in mesh.steady_arms:
        rows.append({zdof[reg]: 1.0})
        rhs.append(case.layout.contact_height - mesh.xyz[reg, 2])
    by = {}
    for i, (s, p, w) in enumerate(
        zip(mesh.dropper_span, mesh.dropper_index, mesh.dropper_wire, strict=True)
    ):
        by[(int(s), int(p), int(w))] = i
    n_masts = case.n_masts
    for w in (1, 2):
        for s in range(1, case.n_spans + 1):
            n = len(case.spans[s - 1].dropper_x)
            if n == 0:
                continue
            first, last = by[(s, 1, w)], by[(s, n, w)]
            zf = mesh.xyz[mesh.droppers[first, 1], 2]
            zl = mesh.xyz[mesh.droppers[last, 1], 2]
            xf, xl = mesh.dropper_x[first], mesh.dropper_x[last]
            depth = case.layout.presag_ratio * case.spans[s - 1].length
            for p in range(2, n):
                i = by[(s, p, w)]
                eta = (mesh.dropper_x[i] - xf) / (xl - xf)
                zi = mesh.xyz[mesh.droppers[i, 1], 2]
                cw = mesh.droppers
                rows.append(
                    {zdof[cw[i, 1]]: 1.0, zdof[cw[first, 1]]: -(1 - eta), zdof[cw[last, 1]]: -eta}
                )
                rhs.append(-depth * 4 * eta * (1 - eta) - zi + (1 - eta) * zf + eta * zl)
            # boundary droppers: pair across the mast, or absolute target next to an anchor
            if s == 1:
                rows.append({zdof[mesh.droppers[first, 1]]: 1.0})
                rhs.append(mesh.presag_target[first] - zf)
            if s == case.n_spans:
                rows.append({zdof[mesh.droppers[last, 1]]: 1.0})
                rhs.append(mesh.presag_target[last] - zl)
            elif len(case.spans[s].dropper_x) > 0 and s + 1 < n_masts:
                nxt = by[(s + 1, 1, w)]
                rows.append({zdof[mesh.droppers[last, 1]]: 1.0, zdof[mesh.droppers[nxt, 1]]: -1.0})
                rhs.append(mesh.xyz[mesh.droppers[nxt, 1], 2] - zl)
            if n == 1 and 1 < s < case.n_spans:
                raise ValueError(f"span {s}: form-finding needs at least 2 droppers per span")
    r, c, v = [], [], []
    for k, row in enumerate(rows):
        for dof_, val in row.items():
            r.append(k)
            c.append(dof_)
            v.append(val)
    C = sp.csr_matrix((v, (r, c)), shape=(len(rows), model.n_dof))
    if C.shape[0] != mesh.n_droppers:
        raise ValueError(
            f"design conditions ({C.shape[0]}) do not match the droppers ({mesh.n_droppers})"
        )
    return C, np.array(rhs)


def design_residuals(model: Model, design: Design) -> tuple[float, float]:
    """What form-finding solves, evaluated at ``design``: the largest residual force of the
    equilibrium (N) and the largest violation of the design conditions ``C u = b`` (m)."""
    model = replace(model, dropper_compression_ratio=1.0)  # the branch form-finding solves on
    delta0 = spring_offsets(model, design.hinge_offset, zero_deviations(model))
    r, _ = residual(model, design.u, design.dropper_length, delta0)
    C, b = design_constraints(model)
    return float(np.max(np.abs(r))), float(np.max(np.abs(C @ design.u - b)))


DESIGN_EQUILIBRIUM_ATOL = 1e-6  # N, the Newton tolerance of form-finding
DESIGN_CONDITION_ATOL = 1e-9  # m, the design conditions C u = b


def load_cached_design(path: str | os.PathLike, model: Model) -> Design:
    """The design of ``model`` cached in ``path`` (:mod:`fem.design_cache`), checked.

    Raises ValueError (naming the file and what failed) if the file is absent, unreadable,
    stale, truncated or corrupt, or the design it holds is not an equilibrium meeting the
    design conditions with this code (:func:`design_residuals`).
    """
    from fem.design_cache import read_design

    design = Design(**read_design(path, model))
    force, height = design_residuals(model, design)
    if not (force < DESIGN_EQUILIBRIUM_ATOL and height < DESIGN_CONDITION_ATOL):
        raise ValueError(
            f"{path}: the design is not an equilibrium of this code (max residual {force:.2e} "
            f"N, design conditions {height:.2e} m): stale"
        )
    return design


def form_find(
    model: Model,
    comm: MPI.Comm,
    *,
    prefix: str = "formfind_",
    cache_dir: str | os.PathLike | None = None,
) -> Design:
    """Nominal dropper lengths meeting the design heights (see ``design_constraints``).

    Equilibrium and the design conditions are solved together by Newton's method on the
    augmented unknowns ``[u, L0]``, after a first equilibrium with guessed lengths.

    With ``cache_dir`` the design is read from its cache file there when one holds a valid
    design of ``model``, else computed and written (:mod:`fem.design_cache`). Collective:
    rank 0 reads and checks the file and broadcasts the design or that there is none, so
    every rank uses the same design or every rank joins the form-finding. The solver options
    of ``prefix`` change only its rounding: a cached design is used whatever they are.
    """
    if cache_dir is None:
        return _form_find(model, comm, prefix)
    from fem.design_cache import design_path, save_design

    path = design_path(cache_dir, model)
    design, reason = None, "absent"
    if comm.Get_rank() == 0 and path.exists():
        try:
            design = load_cached_design(path, model)
        except ValueError as exc:
            reason = str(exc)
    design = comm.bcast(design, root=0)
    if design is not None:
        return design
    if reason != "absent":
        warnings.warn(f"{reason}: form-finding again", stacklevel=2)
    design = _form_find(model, comm, prefix)
    if comm.Get_rank() == 0:
        try:
            save_design(path, model, design)
        except OSError as exc:  # a read-only cache: form-find in every process
            warnings.warn(f"{path}: cannot cache the design ({exc})", stacklevel=2)
    comm.Barrier()  # on return the file is there for every rank
    return design


def _form_find(model: Model, comm: MPI.Comm, prefix: str) -> Design:
    mesh = model.mesh
    n, nd, ns = model.n_dof, mesh.n_droppers, mesh.n_steady_arms
    # designed droppers are all in tension: solve on the tension branch (smooth), check after
    model = replace(model, dropper_compression_ratio=1.0)
    zero_dev = zero_deviations(model)
    h0 = np.zeros(ns)
    delta0 = spring_offsets(model, h0, zero_dev)
    C, b = design_constraints(model)
    Cc = C.tocoo()
    d_dofs = _bar_dofs(model, mesh.droppers)

    def res(x):
        u, L0 = x[:n], x[n:]
        r, _ = residual(model, u, L0, delta0)
        return np.concatenate([r, C @ u - b])

    def jac(x):
        u, L0 = x[:n], x[n:]
        bars = bar_state(model, u, L0)
        Kt = tangent(model, bars).tocoo()
        g = bars.dropper["dN_dL0"][:, None] * bars.dropper["n"]
        blk = np.concatenate([-g, g], axis=1)
        ok = d_dofs >= 0
        rows = [Kt.row, d_dofs[ok], n + Cc.row]
        cols = [Kt.col, (n + np.repeat(np.arange(nd)[:, None], 6, axis=1))[ok], Cc.col]
        vals = [Kt.data, blk[ok], Cc.data]
        A = sp.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(n + nd, n + nd),
        ).tocsr()
        A.sum_duplicates()
        return A

    u0, L00 = _initial_guess(model)
    u0, _ = newton_solve(
        lambda u: residual(model, u, L00, delta0)[0],
        lambda u: tangent(model, bar_state(model, u, L00)),
        u0,
        comm,
        prefix=prefix,
        symmetric=True,
        ordering=track_ordering(model),
    )
    x, report = newton_solve(res, jac, np.concatenate([u0, L00]), comm, prefix=prefix)
    u, L0 = x[:n], x[n:]
    tension = bar_state(model, u, L0).dropper["N"]
    if np.any(tension <= 0.0):
        bad = np.flatnonzero(tension <= 0.0)
        raise ValueError(
            f"form-finding gives {len(bad)} droppers in compression (first at x="
            f"{mesh.dropper_x[bad[0]]:.2f} m): the design heights cannot be held by droppers"
        )
    return Design(
        dropper_length=L0, hinge_offset=h0, u=u, report=report,
        provenance=f"form_find:{model.catenary_fingerprint()}",
    )  # fmt: skip


def static_provenance(design: Design, dev: Deviations) -> str:
    """sha256 of the design's provenance and the exact deviation values ("" if unknown)."""
    if not design.provenance:
        return ""
    h = hashlib.sha256(design.provenance.encode())
    for name in ("dropper", "h_mw", "h_sa", "y_sa"):
        h.update(np.ascontiguousarray(getattr(dev, name), dtype=np.float64).tobytes())
    return h.hexdigest()


# factorised tangents of incumbent states, freed with the state: (state) -> {(comm, prefix): J}
_TANGENTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def track_ordering(model: Model) -> np.ndarray:
    """DOFs sorted by the x of their node (ties by number): the stiffness is then a band
    matrix of half-bandwidth about 25 (full ``ca220``), the ordering of the serial solves."""
    dof_x = np.zeros(model.n_dof)
    free = model.dof >= 0
    dof_x[model.dof[free]] = np.broadcast_to(model.mesh.xyz[:, :1], model.dof.shape)[free]
    return np.lexsort((np.arange(model.n_dof), dof_x))


def incumbent_tangent(
    model: Model, state: StaticState, comm: MPI.Comm, prefix: str = "static_"
) -> FactorisedJacobian:
    """The tangent stiffness of ``state`` factorised once (kept while ``state`` lives)."""
    per_state = _TANGENTS.setdefault(state, {})
    key = (comm.py2f(), comm.Get_size(), prefix)
    if key not in per_state:
        J = tangent(model, bar_state(model, state.u, state.dropper_length))
        per_state[key] = FactorisedJacobian(
            J, comm, prefix, symmetric=True, ordering=track_ordering(model)
        )
    return per_state[key]


def solve_static(
    model: Model,
    design: Design,
    deviations: Deviations | None,
    comm: MPI.Comm,
    *,
    prefix: str = "static_",
    u0: np.ndarray | None = None,
    initial: StaticState | None = None,
    atol: float = 1e-6,
) -> StaticState:
    """Static equilibrium of the as-built catenary (design + deviations).

    Parameters
    ----------
    model, design : the discretisation and its form-found design.
    deviations : as-built deviations (m); None: the design itself.
    comm : communicator of the linear solves (PETSc options ``prefix``).
    u0 : m, start full Newton here (default: the design's displacement).
    initial : a solved state of the same design to start from (the incumbent of an
        identification, a few millimetres away): Newton from ``initial.u`` with its tangent,
        factorised once per ``initial`` and reused by every solve that starts from it, and
        refactorised only after a step that does not contract (modified Newton,
        :func:`fem.newton.newton_solve` with ``first``). The result depends only on (design,
        deviations, initial), never on what ran before in the process.
    atol : N, converged when every residual force is below it.
    """
    dev = zero_deviations(model) if deviations is None else deviations
    if len(dev.dropper) != model.mesh.n_droppers:
        raise ValueError("deviations.dropper has the wrong length")
    L0 = design.dropper_length + dev.dropper
    delta = spring_offsets(model, design.hinge_offset, dev)

    def res(u):
        return residual(model, u, L0, delta)[0]

    def jac(u):
        return tangent(model, bar_state(model, u, L0))

    sym = {"symmetric": True, "ordering": track_ordering(model)}  # the tangent is a stiffness
    if initial is not None:
        if u0 is not None:
            raise ValueError("solve_static: give u0 or initial, not both")
        first, start = incumbent_tangent(model, initial, comm, prefix), initial.u
    else:
        first, start = None, design.u if u0 is None else u0
    u, report = newton_solve(res, jac, start, comm, first=first, prefix=prefix, atol=atol, **sym)
    return StaticState(
        u=u,
        dropper_length=L0,
        spring_offset=delta,
        deviations=dev,
        bars=bar_state(model, u, L0),
        report=report,
        provenance=static_provenance(design, dev),
    )


def solve_static_batch(
    model: Model,
    design: Design,
    deviations: list[Deviations],
    comm: MPI.Comm,
    *,
    initial: StaticState,
    prefix: str = "static_",
    atol: float = 1e-6,
    max_it: int = 50,
    max_ratio: float = 0.25,
    max_step: float = 0.5,
) -> list[StaticState]:
    """Static equilibria of K candidates next to one incumbent ``initial``, solved together.

    One factorisation, the incumbent's tangent (:func:`incumbent_tangent`, shared with
    :func:`solve_static`), and one solve with K right-hand sides per iteration (modified
    Newton, steps limited to ``max_step`` m, converged when every residual force is below
    ``atol`` N). The first step from ``initial.u`` is each candidate's linearised increment
    ``-K_t^-1 R_c(u_inc)`` with ``R_c`` evaluated on the incumbent's dropper branches
    (:func:`branch_model`): a dropper lengthened by more than its static elongation (0.2 mm
    against 6 um on ``ca220-small``) is in compression at the incumbent's displacement,
    before the wire follows, and the residual on that branch (its 0.3 % stiffness) sends the
    first step to the wrong side of the kink, from where the incumbent's taut tangent
    contracts by only 0.997 per step. The next steps are Newton corrections with the true
    residual. A candidate leaves the batch for its own full Newton from ``initial.u``
    (``solve_static(..., u0=initial.u)``) when its residual is not below ``max_ratio`` times
    the residual two steps before (the max norm may stay level for one step: 1.74e-4 ->
    1.61e-4 -> 1.1e-7 N on a messenger-height column) or after ``max_it`` steps. A candidate
    below ``atol`` takes one more correction (kept if it lowers the residual): modified Newton
    contracts linearly and stops just under ``atol`` (2e-11 m from the full solve, which ends
    far below it), and ranks whose incumbents differ by rounding would keep that difference
    instead of converging it away. Each result is its own full solve's equilibrium within
    1e-9 m (``tests/test_batched_static.py``); a column's iterates do not depend on the other
    columns.
    """
    k = len(deviations)
    if k == 0:
        return []
    J = incumbent_tangent(model, initial, comm, prefix)
    devs = [zero_deviations(model) if d is None else d for d in deviations]
    L0 = [design.dropper_length + d.dropper for d in devs]
    delta = [spring_offsets(model, design.hinge_offset, d) for d in devs]
    u = np.repeat(np.asarray(initial.u, dtype=float)[:, None], k, axis=1)
    lin = branch_model(model, initial)
    r = np.stack([residual(lin, u[:, c], L0[c], delta[c])[0] for c in range(k)], axis=1)
    history = [[float(np.max(np.abs(r[:, c])))] for c in range(k)]
    live = [c for c in range(k) if history[c][-1] >= atol]
    done = {c: 0 for c in range(k) if c not in live}
    failed = []
    settled: dict[int, np.ndarray] = {}  # below atol: one more correction from this u
    for it in range(max_it):
        if not live:
            break
        dx = _solve_columns(J, -r[:, live])
        still = []
        for j, c in enumerate(live):
            d = dx[:, j]
            step = min(1.0, max_step / max(float(np.max(np.abs(d))), 1e-300))
            u[:, c] += step * d
            r[:, c] = residual(model, u[:, c], L0[c], delta[c])[0]
            h = history[c]
            h.append(float(np.max(np.abs(r[:, c]))))
            if c in settled:  # the correction after convergence, kept if it helped
                if not h[-1] < h[-2]:
                    u[:, c] = settled[c]
                    h.pop()
                done[c] = it + 1
            elif h[-1] < atol:
                settled[c] = u[:, c].copy()
                still.append(c)
            elif not h[-1] <= max_ratio * h[max(len(h) - 3, 0)]:
                failed.append(c)
            else:
                still.append(c)
        live = still
    failed += live  # not converged in max_it: the candidate's own solve decides
    out: list[StaticState | None] = [None] * k
    for c in failed:  # the candidate's own full Newton from the incumbent's displacement
        out[c] = solve_static(model, design, devs[c], comm, prefix=prefix, u0=initial.u,
                              atol=atol)  # fmt: skip
    for c, n_it in done.items():
        report = NewtonReport(n_it, history[c][-1], tuple(history[c]), 0)
        out[c] = StaticState(
            u=u[:, c].copy(),
            dropper_length=L0[c],
            spring_offset=delta[c],
            deviations=devs[c],
            bars=bar_state(model, u[:, c], L0[c]),
            report=report,
            provenance=static_provenance(design, devs[c]),
        )
    return out


def branch_model(model: Model, initial: StaticState) -> Model:
    """``model`` with every dropper taut in ``initial`` kept on its tensile branch (ratio 1:
    the incumbent's branch of the bar law); droppers compressed in ``initial`` keep theirs."""
    e = bar_state(model, initial.u, initial.dropper_length).dropper["elongation"]
    ratio = np.where(e >= 0.0, 1.0, model.dropper_compression_ratio)
    return replace(model, dropper_compression_ratio=ratio)


def _solve_columns(J: FactorisedJacobian, B: np.ndarray) -> np.ndarray:
    """``J^-1 B`` for the columns of B (n, m): one banded solve with m right-hand sides, or
    one PETSc solve per column."""
    if getattr(J, "_banded", None) is not None:
        J.n_solves += B.shape[1]
        return J._banded.solve(B)
    return np.stack([J.solve(B[:, j]) for j in range(B.shape[1])], axis=1)


def anchor_reactions(model: Model, u: np.ndarray) -> np.ndarray:
    """(n_end_nodes, 3) force (N) the end anchors exert on the wires, in mesh.end_nodes order.

    Each end node belongs to exactly one beam element; its reaction balances that element's
    internal force (elastic + prestress) less the element's gravity load at the node.
    """
    from fem.elements import (
        beam_uniform_load_local,
        element_frames,
        node_transforms,
        tensioned_beam_local_batch,
    )
    from fem.model import gather_translations

    mesh, case = model.mesh, model.case
    props = (case.messenger, case.contact, case.contact)
    disp = gather_translations(model.dof, u)
    slopes = np.where(model.dof[:, 3:] >= 0, u[np.maximum(model.dof[:, 3:], 0)], 0.0)
    out = np.zeros((len(mesh.end_nodes), 3))
    for k, node in enumerate(mesh.end_nodes):
        w = int(mesh.kind[node])
        nodes = mesh.wire_nodes[w]
        first = node == nodes[0]
        a, b = (nodes[0], nodes[1]) if first else (nodes[-2], nodes[-1])
        R, L = element_frames(mesh.xyz[[a]], mesh.xyz[[b]])
        p = props[w]
        Kl, _ = tensioned_beam_local_batch(p.EA, p.EI, p.mass_per_length, p.tension, L)
        T = node_transforms(R)[0]
        ue = np.concatenate([disp[a], slopes[a], disp[b], slopes[b]])
        pre = np.zeros(10)
        pre[0], pre[5] = -p.tension, p.tension
        q_local = R[0] @ np.array([0.0, 0.0, -p.mass_per_length * case.gravity])
        f_int = T.T @ (Kl[0] @ (T @ ue) + pre - beam_uniform_load_local(q_local, L[0]))
        own = f_int[:3] if first else f_int[5:8]
        out[k] = own + np.array([0.0, 0.0, model.point_mass[node] * case.gravity])
    return out


def support_reactions(model: Model, state: StaticState) -> np.ndarray:
    """(n_springs,) force (N) each cantilever spring exerts on the catenary, along its DOF."""
    s = model.springs
    return -s.stiffness * (state.u[s.dof] - state.spring_offset)
