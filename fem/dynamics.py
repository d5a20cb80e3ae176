"""Pantograph-catenary dynamic interaction in modal coordinates: ``simulate(...) -> Dataset``.

The catenary is linear about a static state (``fem.static.StaticState``) in a modal basis that
may come from the nominal geometry; geometry enters only through the static state: the
contact-wire static height along the path and the dropper static elongations. The nonlinear
parts (contact loss on either wire, slack droppers) are solved exactly at each step by
``fem.newmark_kernel`` (see its module docstring for what is exact and what is windowed).

Initial condition: the pantograph at ``x_start`` (default: the contact-start mast) in static
equilibrium under its static uplift pressed on the wires, the catenary at rest in its static
state. A :class:`DynamicState` saved at ``save_state_at`` travels in the result (variables
``state_*``) and restarts a run with another static state (geometry changed ahead only); the
pantograph is carried over to the new static wire height at the restart point
(:func:`follow_static_change`).
"""

from __future__ import annotations

import hashlib
import time
import warnings
from dataclasses import dataclass

import numpy as np
import xarray as xr

from fem.assembly import linearised_operators
from fem.dynamic_state import DynamicState
from fem.elements import hermite_weights
from fem.errors import UserError
from fem.newmark_kernel import (
    CANDIDATE_FIELDS,
    ModalSystem,
    candidate_system,
    run_modal,
    run_modal_batch,
)
from fem.pantograph import pantograph_matrices
from fem.residual_flexibility import (
    RF_FORMAT,
    DropperResidualFlexibility,
    ResidualFlexibility,
    dropper_residual_flexibility,
    load_residual_flexibility,
    residual_flexibility,
    save_residual_flexibility,
    stiffness_inverse,
)
from fem.signal import STAT_NAMES, contact_statistics, lowpass
from fem.time_grid import time_grid

__all__ = [
    "DynamicState",
    "PathGeometry",
    "RESTART_REVISION",
    "contact_residual_flexibility",
    "follow_static_change",
    "modal_system",
    "path_geometry",
    "simulate",
    "simulate_batch",
    "wire_static_at",
]

UZ, BETA = 2, 3
PANTO_DOFS = ["head", "upper_frame", "lower_frame"]


@dataclass(frozen=True, eq=False)
class PathGeometry:
    """Geometry the dynamics read, in global DOF numbers (independent of the modal basis).

    Attributes
    ----------
    wire_start : (3,) offsets of wire A and wire B in the node arrays.
    node_x, node_h, zref_node : node x (m), element length to the next node (m), reference z (m).
    dof_uz, dof_beta : global DOF of uz / beta per node (-1 fixed).
    us_node, bs_node : static uz (m) and beta (-) per node.
    d_order : dropper ids (mesh order) sorted by x; the arrays below are in this order.
    d_x, d_dof_c, d_dof_m, d_n : x (m), contact/messenger end translation DOFs (n_d, 3),
        static unit vector messenger -> contact end.
    k_d, e_s : tensile stiffness EA/L0 (N/m), static elongation (m); r compression ratio.
    sa_order, sa_x, sa_dof, sa_mast, sa_wire : steady arms sorted by x, contact-node uz DOF.
    """

    wire_start: np.ndarray
    node_x: np.ndarray
    node_h: np.ndarray
    zref_node: np.ndarray
    dof_uz: np.ndarray
    dof_beta: np.ndarray
    us_node: np.ndarray
    bs_node: np.ndarray
    d_order: np.ndarray
    d_x: np.ndarray
    d_dof_c: np.ndarray
    d_dof_m: np.ndarray
    d_n: np.ndarray
    k_d: np.ndarray
    e_s: np.ndarray
    r: float
    sa_order: np.ndarray
    sa_x: np.ndarray
    sa_dof: np.ndarray
    sa_mast: np.ndarray
    sa_wire: np.ndarray

    def _element(self, w: int, x: float) -> tuple[int, float, np.ndarray]:
        """Node index k of the wire-w element containing x, xi, and its Hermite weights."""
        lo, hi = self.wire_start[w], self.wire_start[w + 1]
        nx = self.node_x[lo:hi]
        k = lo + int(np.clip(np.searchsorted(nx, x, side="right") - 1, 0, hi - lo - 2))
        xi = (x - self.node_x[k]) / (self.node_x[k + 1] - self.node_x[k])
        return k, xi, hermite_weights(xi, self.node_h[k])

    def static_height(self, w: int, x: float) -> float:
        """Static absolute height (m) of contact wire ``w`` (0 | 1) at x (m)."""
        k, xi, N = self._element(w, x)
        v = np.array([self.us_node[k], self.bs_node[k], self.us_node[k + 1], self.bs_node[k + 1]])
        return float((1 - xi) * self.zref_node[k] + xi * self.zref_node[k + 1] + N @ v)

    def hermite_dofs(self, w: int, x: float) -> tuple[np.ndarray, np.ndarray]:
        """(4,) global DOFs and (4,) weights of the wire-w vertical displacement at x."""
        k, _xi, N = self._element(w, x)
        d = np.array([self.dof_uz[k], self.dof_beta[k], self.dof_uz[k + 1], self.dof_beta[k + 1]])
        return d, N


def path_geometry(model, static) -> PathGeometry:
    """Collect the contact-wire path, droppers and steady arms of ``model`` in ``static``."""
    mesh = model.mesh
    u = static.u
    xs, hs, zr, duz, dbe, us, bs, start = [], [], [], [], [], [], [], [0]
    for w in (1, 2):
        nodes = np.asarray(mesh.wire_nodes[w])
        xyz = mesh.xyz[nodes]
        xs.append(xyz[:, 0])
        hs.append(np.append(np.linalg.norm(np.diff(xyz, axis=0), axis=1), 0.0))
        zr.append(xyz[:, 2])
        a, b = model.dof[nodes, UZ], model.dof[nodes, BETA]
        duz.append(a)
        dbe.append(b)
        us.append(np.where(a >= 0, u[np.maximum(a, 0)], 0.0))
        bs.append(np.where(b >= 0, u[np.maximum(b, 0)], 0.0))
        start.append(start[-1] + len(nodes))
    d_order = np.argsort(mesh.dropper_x, kind="stable")
    dr = mesh.droppers[d_order]
    L0 = np.asarray(static.dropper_length)[d_order]
    sa_x = mesh.xyz[mesh.steady_arms[:, 1], 0]
    sa_order = np.argsort(sa_x, kind="stable")
    sa_nodes = mesh.steady_arms[sa_order, 1]
    return PathGeometry(
        wire_start=np.array(start, dtype=np.int64),
        node_x=np.concatenate(xs),
        node_h=np.concatenate(hs),
        zref_node=np.concatenate(zr),
        dof_uz=np.concatenate(duz).astype(np.int64),
        dof_beta=np.concatenate(dbe).astype(np.int64),
        us_node=np.concatenate(us),
        bs_node=np.concatenate(bs),
        d_order=d_order,
        d_x=np.asarray(mesh.dropper_x, dtype=float)[d_order],
        d_dof_c=model.dof[dr[:, 1], :3].astype(np.int64),
        d_dof_m=model.dof[dr[:, 0], :3].astype(np.int64),
        d_n=np.asarray(static.dropper_direction)[d_order],
        k_d=model.dropper_EA / L0,
        e_s=np.asarray(static.dropper_elongation, dtype=float)[d_order],
        r=float(model.dropper_compression_ratio),
        sa_order=sa_order,
        sa_x=sa_x[sa_order],
        sa_dof=model.dof[sa_nodes, UZ].astype(np.int64),
        sa_mast=np.asarray(mesh.steady_arm_mast)[sa_order],
        sa_wire=np.asarray(mesh.steady_arm_wire)[sa_order],
    )


def _rows_of(basis_dof: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    """Row of each global DOF in the basis (-1 if fixed or not stored)."""
    dofs = np.asarray(dofs, dtype=np.int64)
    pos = np.searchsorted(basis_dof, np.maximum(dofs, 0))
    pos = np.minimum(pos, len(basis_dof) - 1)
    ok = (dofs >= 0) & (basis_dof[pos] == dofs)
    return np.where(ok, pos, -1).astype(np.int64)


_RF_CACHE: dict = {}
_RF_CACHE_SIZE = 4


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.shape, a.dtype.str)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def basis_key(basis, n: int) -> tuple:
    """Identifies the lowest ``n`` modes of ``basis`` for in-memory caches: its fingerprint, a
    digest of its frequencies and of a sample of its shapes, and the shapes' size."""
    freq = np.asarray(basis.frequency_hz, dtype=float)
    shapes = np.asarray(basis.shapes)
    sample = shapes[:: max(1, shapes.shape[0] // 64), : min(n, 64)]
    return (str(getattr(basis, "fingerprint", "")), _digest(freq, sample), shapes.shape, n)


def _dropper_rows(geo: PathGeometry, bdof: np.ndarray, Phi: np.ndarray) -> np.ndarray:
    """(n_d, n) modal rows ``n_d . (Phi[contact end] - Phi[messenger end])`` (1/sqrt(kg)).

    One component at a time, in place ((n_d, n) temporaries, not (n_d, 3, n)): the same
    operations in the same order as the sum over the three components, bit for bit."""
    rc = _rows_of(bdof, geo.d_dof_c.ravel()).reshape(geo.d_dof_c.shape)
    rm = _rows_of(bdof, geo.d_dof_m.ravel()).reshape(geo.d_dof_m.shape)
    out = np.zeros((len(rc), Phi.shape[1]))
    for c in range(3):
        a = Phi[np.maximum(rc[:, c], 0)]  # a fixed end (row -1) contributes zero
        a[rc[:, c] < 0] = 0.0
        b = Phi[np.maximum(rm[:, c], 0)]
        b[rm[:, c] < 0] = 0.0
        a -= b
        a *= geo.d_n[:, c, None]
        out += a
    return out


def residual_flexibility_key(model, static, basis, n: int, band: float) -> str:
    """sha256 naming a residual flexibility on disk: the basis (fingerprint, a digest of its
    frequencies and sampled shapes, the modes used), the static state its K comes from (its
    provenance, else its u and dropper lengths), the discretisation and the band."""
    provenance = getattr(static, "provenance", "")
    blob = repr(
        (
            RF_FORMAT,
            model.fingerprint(),
            provenance or _digest(static.u, static.dropper_length),
            basis_key(basis, n),
            float(band),
        )
    )
    return hashlib.sha256(blob.encode()).hexdigest()


def contact_residual_flexibility(
    model, static, basis, n_modes: int | None = None, *, band: float = 5.0
) -> tuple[ResidualFlexibility, DropperResidualFlexibility]:
    """Residual flexibility for the lowest ``n_modes`` of ``basis``: contact wires, droppers.

    ``fem.residual_flexibility.residual_flexibility`` and ``dropper_residual_flexibility``
    with ``K`` linearised about ``static`` (one sparse LU), nodes in the order of
    :func:`path_geometry`, droppers sorted by x. Cached in memory per (model, static, basis,
    n_modes, band); the basis is identified by its fingerprint and a sample of its shapes.
    When ``basis`` comes from the on-disk cache, also cached on disk beside it
    (:func:`residual_flexibility_key`): computed once per basis and static state, by the first
    process that needs it; a damaged or stale file is recomputed and replaced.
    """
    from fem.modal_basis import derived_path

    freq = np.asarray(basis.frequency_hz, dtype=float)
    n = freq.shape[0] if n_modes is None else int(n_modes)
    key = (
        model.fingerprint(),
        _digest(static.u, static.dropper_length),
        *basis_key(basis, n),
        float(band),
    )
    if key in _RF_CACHE:
        return _RF_CACHE[key]
    disk_key = residual_flexibility_key(model, static, basis, n, band)
    path = derived_path(basis, f"rf-{disk_key[:40]}.npz")
    if path is not None and path.exists():
        try:
            rf = load_residual_flexibility(path, disk_key)
        except ValueError as exc:
            warnings.warn(f"{exc}: recomputing it", stacklevel=2)
        else:
            _remember_rf(key, rf)
            return rf
    rf = _compute_residual_flexibility(model, static, basis, n, band)
    if path is not None:
        try:
            save_residual_flexibility(path, *rf, key=disk_key)
        except OSError as exc:  # a read-only cache: compute in every process
            warnings.warn(f"{path}: cannot cache the residual flexibility ({exc})", stacklevel=2)
    _remember_rf(key, rf)
    return rf


def _remember_rf(key: tuple, rf: tuple) -> None:
    while len(_RF_CACHE) >= _RF_CACHE_SIZE:
        _RF_CACHE.pop(next(iter(_RF_CACHE)))
    _RF_CACHE[key] = rf


def _compute_residual_flexibility(
    model, static, basis, n: int, band: float
) -> tuple[ResidualFlexibility, DropperResidualFlexibility]:
    freq = np.asarray(basis.frequency_hz, dtype=float)
    shapes = np.asarray(basis.shapes)
    geo = path_geometry(model, static)
    h_max = float(np.max(np.diff(geo.node_x)[np.diff(geo.node_x) > 0]))
    if band < 2.0 * h_max:
        raise UserError(
            f"simulate: residual_band: must be >= 2 x element length = {2 * h_max:g} m, "
            f"got {band:g}"
        )
    order = np.argsort(freq, kind="stable")[:n]
    bdof = np.asarray(basis.dof, dtype=np.int64)
    node_dofs = np.stack([geo.dof_uz, geo.dof_beta], axis=1)
    r = _rows_of(bdof, node_dofs.ravel()).reshape(node_dofs.shape)
    phi = np.where((r >= 0)[..., None], shapes[np.maximum(r, 0)][..., order], 0.0)
    K, _ = linearised_operators(model, static)
    w2 = (2.0 * np.pi * freq[order]) ** 2
    # DOFs ordered along the track: K is a narrow band matrix, K^-1 near the diagonal is read
    # from its selected inverse (fem.banded_inverse), no solves
    dof_x = np.zeros(K.shape[0])
    free = model.dof >= 0
    dof_x[model.dof[free]] = np.broadcast_to(model.mesh.xyz[:, :1], model.dof.shape)[free]
    lu = stiffness_inverse(K, node_dofs, geo.node_x, band, dof_x=dof_x)
    rf = residual_flexibility(K, node_dofs, geo.node_x, phi, w2, band=band, lu=lu)
    nd = len(geo.d_x)
    B = np.zeros((K.shape[0], nd))
    for c in range(3):
        for dofs, sgn in ((geo.d_dof_c[:, c], 1.0), (geo.d_dof_m[:, c], -1.0)):
            ok = dofs >= 0
            np.add.at(B, (dofs[ok], np.flatnonzero(ok)), sgn * geo.d_n[ok, c])
    rb = _rows_of(bdof, np.flatnonzero(np.any(B != 0, axis=1)))
    if np.any(rb < 0):
        raise UserError("simulate: basis: dropper end DOFs missing from the modal basis rows")
    d_rows = _dropper_rows(geo, bdof, shapes)[:, order]
    rfd = dropper_residual_flexibility(
        K, B, d_rows, geo.d_x, node_dofs, geo.node_x, geo.wire_start, phi, w2, band=band, lu=lu
    )
    return rf, rfd


def _share_rows32(sys, basis, whole_basis: bool) -> None:
    """Give the kernel's float32 row copy (``float32_rows``) from the basis cache: a shared
    memory map (``fem.modal_basis.cached_rows32``) instead of a private copy per process.
    Only when the run uses the whole basis in its order; otherwise the kernel copies."""
    from fem import newmark_kernel as nk
    from fem.modal_basis import cached_rows32

    if not whole_basis or sys.rows_key is None:
        return
    used = np.unique(np.concatenate([sys.row_uz, sys.row_beta, sys.sa_row]))
    used = used[used >= 0]
    k = (sys.rows_key, hashlib.sha1(np.ascontiguousarray(used).tobytes()).hexdigest())
    if used.size == 0 or k in nk._PHI32_CACHE:
        return
    rows32 = cached_rows32(basis, used)
    if rows32 is not None:
        while len(nk._PHI32_CACHE) >= nk._PHI32_CACHE_SIZE:
            nk._PHI32_CACHE.pop(next(iter(nk._PHI32_CACHE)))
        nk._PHI32_CACHE[k] = rows32


def modal_system(
    model,
    static,
    basis,
    n_modes: int | None = None,
    slack: bool = True,
    *,
    static_correction: bool = True,
    residual_band: float = 5.0,
    dropper_correction: bool = False,
    basis_static=None,
    float32_rows: bool = True,
):
    """Kernel arrays for ``model`` in ``static`` with the lowest ``n_modes`` of ``basis``;
    with ``static_correction`` the contact wires' residual flexibility of the truncated modes
    (:func:`contact_residual_flexibility`, ``residual_band`` m) enters the contact law. With
    ``float32_rows`` and a cached basis, the kernel's float32 rows are the shared file of
    :func:`fem.modal_basis.cached_rows32`."""
    case = model.case
    freq = np.asarray(basis.frequency_hz, dtype=float)
    n_all = freq.shape[0]
    n = n_all if n_modes is None else int(n_modes)
    if not 1 <= n <= n_all:
        raise UserError(f"simulate: n_modes: must be in 1..{n_all} (modes in the basis), got {n}")
    order = np.argsort(freq, kind="stable")[:n]
    shapes = np.asarray(basis.shapes)
    if np.array_equal(order, np.arange(n)) and n == n_all:
        Phi = np.ascontiguousarray(shapes, dtype=np.float64)
    else:
        Phi = np.ascontiguousarray(shapes[:, order], dtype=np.float64)
    w = 2.0 * np.pi * freq[order]
    sim = case.simulation
    geo = path_geometry(model, static)
    bdof = np.asarray(basis.dof, dtype=np.int64)
    row_uz = _rows_of(bdof, geo.dof_uz)
    row_beta = _rows_of(bdof, geo.dof_beta)

    # the basis holds each dropper's tensile stiffness k0 along its direction n0 in the state
    # it was extracted about; slack must remove exactly that: another direction or stiffness
    # (the candidate's own) would leave a negative stiffness and an unstable run
    basis_geo = geo if basis_static is None else path_geometry(model, basis_static)
    if slack and len(geo.d_x):
        D = _dropper_rows(basis_geo, bdof, Phi)
        kappa = (1.0 - geo.r) * basis_geo.k_d
        d_x, e_s = geo.d_x, geo.e_s
    else:
        D = np.zeros((0, n))
        kappa = d_x = e_s = np.zeros(0)
    act_static = (e_s < 0.0).astype(np.uint8)
    pm = pantograph_matrices(case.pantograph)
    sys = ModalSystem(
        omega2=w**2,
        cdamp=sim.rayleigh_alpha + sim.rayleigh_beta * w**2,
        Phi=Phi,
        wire_start=geo.wire_start,
        node_x=geo.node_x,
        node_h=geo.node_h,
        row_uz=row_uz,
        row_beta=row_beta,
        zref_node=geo.zref_node,
        zs_node=geo.us_node,
        bs_node=geo.bs_node,
        D=D,
        d_x=np.ascontiguousarray(d_x),
        kappa=np.ascontiguousarray(kappa),
        e_s=np.ascontiguousarray(e_s),
        c_off=-kappa * np.minimum(e_s, 0.0),
        act_static=act_static,
        sa_row=_rows_of(bdof, geo.sa_dof),
        sa_x=geo.sa_x,
        pM=pm.M,
        pC=pm.C,
        pK=pm.K,
        f_static=pm.static_force,
        kc=pm.contact_stiffness,
        rows_key=basis_key(basis, n),
    )
    if float32_rows:
        _share_rows32(sys, basis, n == n_all and np.array_equal(order, np.arange(n)))
    if static_correction:
        # R = K^-1 - Phi W^-2 Phi^T belongs with the basis: K of the state the basis was
        # extracted about (``basis_static``; default the run's own static state)
        rf_static = static if basis_static is None else basis_static
        rf, rfd = contact_residual_flexibility(model, rf_static, basis, n, band=residual_band)
        sys.rf_ptr, sys.rf_nbr, sys.rf_blk = rf.ptr, rf.nbr, rf.block
        if slack and len(geo.d_x) and dropper_correction:
            sys.rdd, sys.rdc_lo, sys.rdc = rfd.dd, rfd.dc_lo, rfd.dc
    return sys, geo, pm


def _candidate_of(shared: ModalSystem, model, static, slack: bool) -> tuple:
    """The kernel system of ``static`` as a batch member of ``shared`` (same basis, rows,
    ``basis_static``): its own static wire heights and dropper elongations, computed as
    :func:`modal_system` computes them; and its :class:`PathGeometry`."""
    geo = path_geometry(model, static)
    if slack and len(geo.d_x):
        e_s = geo.e_s
    else:
        e_s = np.zeros(0)
    arrays = dict(
        zs_node=geo.us_node,
        bs_node=geo.bs_node,
        e_s=np.ascontiguousarray(e_s),
        c_off=-shared.kappa * np.minimum(e_s, 0.0),
        act_static=(e_s < 0.0).astype(np.uint8),
    )
    assert set(arrays) == set(CANDIDATE_FIELDS)
    return candidate_system(shared, **arrays), geo


def initial_contact(geo: PathGeometry, pm, x0: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Head height H (m) pressing the wires with the static force; per-wire forces (N); z (m)."""
    zs = np.array([geo.static_height(0, x0), geo.static_height(1, x0)])
    kc, F0 = pm.contact_stiffness, pm.static_force
    lo, hi = np.sort(zs)
    H = lo + F0 / kc  # only the lower wire touched
    if H > hi:
        H = 0.5 * (lo + hi + F0 / kc)  # both wires touched
    F = kc * np.maximum(0.0, H - zs)
    z = pm.static_displacement(float(F.sum()))
    return H, F, z


# 2: a restart on another static state carries the pantograph over (session 6); results of
# restarted runs differ from revision 1's, so resume keys include it
RESTART_REVISION = 2
SLOPE_STEP_M = 0.01  # m: central difference of the static height for its slope


def wire_static_at(geo: PathGeometry, x: float) -> np.ndarray:
    """(2, 2): static height (m) and slope (1) of each contact wire at ``x`` (m)."""
    d = SLOPE_STEP_M
    return np.array(
        [
            [geo.static_height(w, x), (geo.static_height(w, x + d) - geo.static_height(w, x - d))
             / (2 * d)]
            for w in range(2)
        ]
    )  # fmt: skip


def follow_static_change(state: DynamicState, geo: PathGeometry, pm) -> DynamicState:
    """The restart ``state`` carried over to the static state of ``geo``.

    A candidate whose geometry differs ahead of the restart still has a slightly different
    static wire height at the restart point (a dropper's static change spills tens of metres
    upstream). The candidate's own run has its pantograph following that height; the saved
    state's pantograph follows the incumbent's. Without a correction the head starts pressed
    into (or lifted off) the candidate's wire by the height difference, and the penalty
    contact turns that into a force transient; on ``ca220-small`` it was 70-100 % of a 0.2 mm
    Jacobian column of the first dropper pair of a span, restarting 10-20 m before it. The
    pantograph displacements and velocities are moved by its quasi-static response to the
    change of the touched wires' static height (m) and slope (1, times the speed) at the
    restart point, the contact set kept; the catenary's modal state is kept."""
    if state.wire_static is None:
        return state
    now = wire_static_at(geo, state.x)
    dh, dslope = (now - state.wire_static).T
    touched = state.contact.astype(bool)
    if not touched.any():
        return state
    kc = pm.contact_stiffness
    a = pm.K.copy()
    a[0, 0] += kc * touched.sum()
    unit = np.linalg.solve(a, np.array([kc, 0.0, 0.0]))  # response to 1 m of imposed height
    out = state.copy()
    out.z = out.z + unit * float(dh[touched].sum())
    out.zd = out.zd + unit * state.speed * float(dslope[touched].sum())
    out.wire_static = now
    return out


def simulate(
    model,
    static,
    basis,
    *,
    speed_kmh: float | None = None,
    n_modes: int | None = None,
    time_step: float | None = None,
    x_start: float | None = None,
    x_end: float | None = None,
    slack: bool = True,
    state: DynamicState | xr.Dataset | None = None,
    save_state_at: float | None = None,
    history: xr.Dataset | None = None,
    window_behind: float = 20.0,
    window_ahead: float = 20.0,
    window_steady_arm: float = 60.0,
    static_correction: bool = True,
    residual_band: float = 5.0,
    dropper_correction: bool = False,
    float32_rows: bool = True,
    basis_static=None,
) -> xr.Dataset:
    """Run the pantograph along the catenary and return contact force, uplift and statistics.

    Parameters
    ----------
    model, static, basis : ``fem.model.Model``, ``fem.static.StaticState``, ``ModalBasis``
        (``frequency_hz``, ``dof``, ``shapes``); the basis may be of the nominal geometry.
    speed_kmh : km/h (case default). n_modes : lowest modes used (all). time_step : s (case).
    x_start : m, contact start (case ``contact_start_mast``). x_end : m, end of the run
        (default: 5 m past the last analysis mast, for the filter's edge).
    slack : model dropper slack (False: linear droppers).
    state : restart from this :class:`DynamicState` (or a result holding ``state_*``); the run
        continues on the same time grid, so with the same static it reproduces the
        uninterrupted run exactly.
    save_state_at : m, save the state at the first step at or past this x (``state_*`` vars).
    history : the result of the run ``state`` came from; its samples up to the restart are
        prepended so filtering and statistics cover the whole run.
    window_behind, window_ahead : m, dropper monitoring window (see ``fem.newmark_kernel``).
    window_steady_arm : m, steady arms within this distance have their uplift computed.
    static_correction : add the quasi-static residual flexibility of the truncated modes to
        the contact law (mode-acceleration correction; ``fem.residual_flexibility``).
        False: plain modal truncation.
    basis_static : the static state the basis was extracted about (default ``static``): its
        K defines the residual flexibility (factorised once when many geometries share one
        basis) and its dropper directions and stiffnesses are what slack removes.
    residual_band : m, band of the stored residual flexibility (>= 2 element lengths): the
        contact-contact result does not depend on it; dropper-contact couplings farther
        than this are dropped.
    dropper_correction : with ``static_correction``, also the slack droppers' residual
        flexibility (with each other, full; with the contact points, within the band).
        Off by default: measured not to help (see tests/test_dynamics.py).
    float32_rows : the kernel reads shape and dropper rows in float32 (default: half the
        memory traffic per step; modal states and all sums stay float64; it changes the
        filtered force by ~1e-5 N, ``tests/test_dynamics.py``). False: float64 rows, the exact
        modal algebra (verification). A restart must use the same setting to reproduce a run
        bit for bit.

    Returns
    -------
    xarray.Dataset with dims time, wire, panto_dof, mast, dropper (see module doc of
    ``fem.dynamics`` and the ``units``/``long_name`` attributes).
    """
    return _simulate(
        model,
        [static],
        basis,
        speed_kmh=speed_kmh,
        n_modes=n_modes,
        time_step=time_step,
        x_start=x_start,
        x_end=x_end,
        slack=slack,
        state=state,
        save_state_at=save_state_at,
        history=history,
        window_behind=window_behind,
        window_ahead=window_ahead,
        window_steady_arm=window_steady_arm,
        static_correction=static_correction,
        residual_band=residual_band,
        dropper_correction=dropper_correction,
        float32_rows=float32_rows,
        basis_static=basis_static,
    )[0]


def simulate_batch(
    model,
    statics: list,
    basis,
    *,
    speed_kmh: float | None = None,
    n_modes: int | None = None,
    time_step: float | None = None,
    x_start: float | None = None,
    x_end: float | None = None,
    slack: bool = True,
    state: DynamicState | xr.Dataset | None = None,
    history: xr.Dataset | None = None,
    window_behind: float = 20.0,
    window_ahead: float = 20.0,
    window_steady_arm: float = 60.0,
    static_correction: bool = True,
    residual_band: float = 5.0,
    dropper_correction: bool = False,
    float32_rows: bool = True,
    basis_static=None,
) -> list[xr.Dataset]:
    """:func:`simulate` for K static states on one basis, advanced together in one batched
    time loop (``fem.newmark_kernel.run_modal_batch``): one result per static state, each as
    its own :func:`simulate` run gives it to rounding (``tests/test_batched_kernel.py``: 1e-9 N
    on the filtered force, equal slack counts). K = 1 runs the batched loop too: a candidate's
    bits are the same in any batch, of any size, at any place (not those of :func:`simulate`,
    whose kernel reduces over the modes in another order).

    The candidates share the basis, ``basis_static`` (required unless K = 1: the dropper rows
    and the residual flexibility must be the batch's), the time grid and the restart
    ``state`` (each carried over to its own static state); no ``save_state_at``.
    ``wall_time_s`` of each result is the batch's time loop divided by K (s).
    """
    if len(statics) > 1 and basis_static is None:
        raise UserError("simulate_batch: basis_static: needed for a batch of static states")
    return _simulate(
        model,
        list(statics),
        basis,
        batched=True,
        save_state_at=None,
        speed_kmh=speed_kmh,
        n_modes=n_modes,
        time_step=time_step,
        x_start=x_start,
        x_end=x_end,
        slack=slack,
        state=state,
        history=history,
        window_behind=window_behind,
        window_ahead=window_ahead,
        window_steady_arm=window_steady_arm,
        static_correction=static_correction,
        residual_band=residual_band,
        dropper_correction=dropper_correction,
        float32_rows=float32_rows,
        basis_static=basis_static,
    )


def _simulate(
    model,
    statics: list,
    basis,
    *,
    batched: bool = False,
    speed_kmh: float | None = None,
    n_modes: int | None = None,
    time_step: float | None = None,
    x_start: float | None = None,
    x_end: float | None = None,
    slack: bool = True,
    state: DynamicState | xr.Dataset | None = None,
    save_state_at: float | None = None,
    history: xr.Dataset | None = None,
    window_behind: float = 20.0,
    window_ahead: float = 20.0,
    window_steady_arm: float = 60.0,
    static_correction: bool = True,
    residual_band: float = 5.0,
    dropper_correction: bool = False,
    float32_rows: bool = True,
    basis_static=None,
) -> list[xr.Dataset]:
    case = model.case
    sim = case.simulation
    mast_x = case.mast_x
    dt = float(sim.time_step if time_step is None else time_step)
    if not 0.0 < dt < 0.1:
        raise UserError(f"simulate: time_step: must be in (0, 0.1) s, got {dt}")
    f_cut = sim.filter_cutoff_hz
    if dt > 1.0 / (20.0 * f_cut):
        warnings.warn(
            f"time_step {dt} s is coarse for the {f_cut} Hz band (> 1/(20 f_cut) = "
            f"{1 / (20 * f_cut):.3g} s)",
            stacklevel=2,
        )
    v_kmh = float(sim.speed_kmh if speed_kmh is None else speed_kmh)
    if not 0.0 < v_kmh <= 500.0:
        raise UserError(f"simulate: speed_kmh: must be in (0, 500] km/h, got {v_kmh}")
    v = v_kmh / 3.6
    if isinstance(state, xr.Dataset):
        state = DynamicState.from_dataset(state)
    restart = state
    cands = []
    for static in statics:
        state = restart
        if not cands:
            sys, geo, pm = modal_system(
                model,
                static,
                basis,
                n_modes,
                slack,
                static_correction=static_correction,
                residual_band=residual_band,
                dropper_correction=dropper_correction,
                basis_static=basis_static,
                float32_rows=float32_rows,
            )
        else:  # a batch member: the first system with this static state's arrays
            sys, geo = _candidate_of(cands[0][0], model, static, slack)
        xw0 = max(geo.node_x[0], geo.node_x[geo.wire_start[1]])
        xw1 = min(geo.node_x[geo.wire_start[1] - 1], geo.node_x[-1])
        a0, a1 = sim.analysis_masts
        if state is not None:
            if x_start is not None and abs(x_start - state.x_start) > 1e-12:
                raise UserError("simulate: x_start: must equal the restart state's x_start")
            x_start = state.x_start
        if x_end is None:  # the default end, kept inside the wires
            x_end = min(time_grid(case).x_end, xw1 - 1e-6)
        grid = time_grid(case, speed_kmh=v_kmh, time_step=dt, x_start=x_start, x_end=x_end)
        xs, xe, n_total = grid.x_start, grid.x_end, grid.n_steps
        if not xw0 <= xs < xe < xw1:
            raise UserError(
                f"simulate: x_start/x_end: need {xw0:g} <= x_start < x_end < {xw1:g} m, "
                f"got {xs:g}, {xe:g}"
            )
        if state is None:
            H, F0w, z0 = initial_contact(geo, pm, xs)
            state = DynamicState(
                step=0, time_step=dt, speed=v, x_start=xs, h_ref=H - z0[0],
                q=np.zeros(sys.n_modes), qd=np.zeros(sys.n_modes), qdd=np.zeros(sys.n_modes),
                z=z0, zd=np.zeros(3), zdd=np.zeros(3), contact=(F0w > 0).astype(np.uint8),
                slack=sys.act_static.copy(), window=np.zeros(2, dtype=np.int64),
                slack_count=np.zeros(len(sys.d_x), dtype=np.int64),
            )  # fmt: skip
            # consistent catenary accelerations: the contact forces act from t = 0
            for w in range(2):
                dofs, N = geo.hermite_dofs(w, xs)
                rows = _rows_of(np.asarray(basis.dof, dtype=np.int64), dofs)
                for r, nw in zip(rows, N, strict=True):
                    if r >= 0:
                        state.qdd += F0w[w] * nw * sys.Phi[r]
            first = {
                "F": F0w,
                "z": z0,
                "wire_z": [geo.static_height(0, xs), geo.static_height(1, xs)],
            }
        else:
            if abs(state.time_step - dt) > 0 or abs(state.speed - v) > 1e-12:
                raise UserError("simulate: state: time_step and speed must equal the saved run's")
            if state.n_modes != sys.n_modes or len(state.slack) != len(sys.d_x):
                raise UserError(
                    "simulate: state: n_modes / slack setting differ from the saved run"
                )
            first = None
            state = follow_static_change(state, geo, pm)
        cands.append((sys, geo, pm, state, first))
    state = cands[0][3]
    n_run = n_total - state.step
    if n_run <= 0:
        raise UserError(f"simulate: x_end: {xe:g} m is not past the restart point {state.x:g} m")
    windows = dict(
        window_behind=window_behind,
        window_ahead=window_ahead,
        window_sa=window_steady_arm,
        float32_rows=bool(float32_rows),
    )
    t0 = time.perf_counter()
    if not batched:
        sys, geo, pm, state, first = cands[0]
        run_state = state.copy()  # the kernel advances it in place
        saved = None
        if save_state_at is not None:
            n_save = int(np.ceil((save_state_at - xs) / (v * dt) - 1e-9)) - state.step
            if not 0 < n_save < n_run:
                raise UserError(f"simulate: save_state_at: {save_state_at} m is outside the run")
            o1 = run_modal(sys, run_state, n_save, **windows)
            saved = run_state.copy()
            saved.wire_static = wire_static_at(geo, saved.x)
            o2 = run_modal(sys, run_state, n_run - n_save, **windows)
            outs = [o1, o2]
        else:
            outs = [run_modal(sys, run_state, n_run, **windows)]
        runs = [(outs, run_state, saved)]
    else:  # one batched loop; no saved state
        if save_state_at is not None:
            raise UserError("simulate: save_state_at: not with a batch of static states")
        run_states = [c[3].copy() for c in cands]
        batch = run_modal_batch([c[0] for c in cands], run_states, n_run, **windows)
        runs = [([o], rs, None) for o, rs in zip(batch, run_states, strict=True)]
    wall = (time.perf_counter() - t0) / len(cands)  # s per candidate
    results = []
    for (sys, geo, _pm, state, first), (outs, run_state, saved) in zip(cands, runs, strict=True):
        steps = np.arange(state.step + 1, n_total + 1)
        F = np.concatenate([o.force for o in outs])
        Z = np.concatenate([o.z for o in outs])
        WZ = np.concatenate([o.wire_z for o in outs])
        SA = np.concatenate([o.uplift_sa for o in outs])
        NS = np.concatenate([o.n_slack for o in outs])
        slack_count = run_state.slack_count
        n_fail = sum(o.n_fail for o in outs)
        if first is not None:
            steps = np.concatenate([[0], steps])
            F = np.vstack([first["F"], F])
            Z = np.vstack([first["z"], Z])
            WZ = np.vstack([first["wire_z"], WZ])
            SA = np.vstack([np.full(SA.shape[1], np.nan), SA])
            NS = np.concatenate([[int(sys.act_static.sum())], NS])
        # uplift per (mast, wire)
        masts = np.arange(1, case.n_masts + 1)
        UP = np.full((len(steps), case.n_masts, 2), np.nan)
        for j in range(len(geo.sa_x)):
            UP[:, geo.sa_mast[j] - 1, geo.sa_wire[j] - 1] = SA[:, j]
        counts = np.zeros(len(model.mesh.dropper_x), dtype=np.int64)
        if slack and len(geo.d_x):
            counts[geo.d_order] = slack_count
        ds = _build_dataset(model, steps, dt, xs, v, F, Z, WZ, UP, NS, counts, masts)
        if history is not None:
            keep = history.time.values < steps[0] * dt - 0.5 * dt
            hist = history.drop_vars(
                [k for k in history.data_vars if "time" not in history[k].dims]
            )
            hist = hist.drop_vars([k for k in ("contact_force_filtered",) if k in hist])
            ds = xr.concat([hist.isel(time=keep), ds], dim="time", data_vars="minimal",
                           coords="minimal", compat="override", join="outer")  # fmt: skip
        _finish(ds, case, dt, f_cut, mast_x[a0 - 1], mast_x[a1 - 1])
        ds.attrs.update(
            wall_time_s=wall,
            simulated_time_s=float(n_run * dt),
            time_step_s=dt,
            n_modes=int(sys.n_modes),
            speed_kmh=v_kmh,
            x_start_m=xs,
            x_end_m=float(xs + v * n_total * dt),
            restart_x_m=float(state.x) if first is None else float("nan"),
            h_ref_m=float(state.h_ref),
            active_set_failures=int(n_fail),
            window_behind_m=window_behind,
            window_ahead_m=window_ahead,
            slack=int(bool(slack)),
            static_correction=int(bool(static_correction)),
            dropper_correction=int(bool(static_correction and dropper_correction and slack)),
            residual_band_m=float(residual_band),
            float32_rows=int(bool(float32_rows)),
            basis_fingerprint=str(getattr(basis, "fingerprint", "")),
        )
        if saved is not None:
            ds = ds.merge(saved.to_dataset(), combine_attrs="override")
            ds.attrs.update(saved.to_dataset().attrs)
        results.append(ds)
    return results


def _at(units: str, long_name: str = "") -> dict:
    return {"units": units, "long_name": long_name} if long_name else {"units": units}


def _build_dataset(model, steps, dt, xs, v, F, Z, WZ, UP, NS, counts, masts) -> xr.Dataset:
    mesh = model.mesh
    t = steps * dt
    tw, twm = ("time", "wire"), ("time", "mast", "wire")
    return xr.Dataset(
        {
            "contact_force": ("time", F.sum(axis=1), _at("N", "contact force, raw, both wires")),
            "contact_force_wire": (tw, F, _at("N", "contact force per wire, raw")),
            "pantograph_displacement": (
                ("time", "panto_dof"),
                Z,
                _at("m", "pantograph displacement from the unloaded state"),
            ),
            "wire_height_at_contact": (tw, WZ, _at("m", "contact wire height at the pantograph")),
            "uplift_steady_arm": (
                twm,
                UP,
                _at(
                    "m", "dynamic uplift of the contact wire at the steady arm (NaN: not computed)"
                ),
            ),
            "n_slack_droppers": ("time", NS.astype(np.int32), _at("1", "slack droppers")),
            "dropper_slack_count": ("dropper", counts, _at("1", "taut-to-slack transitions")),
        },
        coords={
            "time": ("time", t, _at("s")),
            "x": ("time", xs + v * t, _at("m", "pantograph position")),
            "wire": ("wire", np.array([1, 2]), _at("1")),
            "panto_dof": ("panto_dof", PANTO_DOFS),
            "mast": ("mast", masts, _at("1")),
            "dropper": ("dropper", np.arange(mesh.n_droppers), _at("1")),
            "dropper_span": ("dropper", np.asarray(mesh.dropper_span), _at("1")),
            "dropper_index": ("dropper", np.asarray(mesh.dropper_index), _at("1")),
            "dropper_wire": ("dropper", np.asarray(mesh.dropper_wire), _at("1")),
            "dropper_x": ("dropper", np.asarray(mesh.dropper_x, dtype=float), _at("m")),
        },
    )


def _finish(ds: xr.Dataset, case, dt: float, f_cut: float, xa: float, xb: float) -> None:
    """Filtered force and statistics over the analysis sector [xa, xb] (m), in place."""
    ff = lowpass(ds.contact_force.values, dt, f_cut)
    lname = f"contact force, {f_cut:g} Hz zero-phase low-pass"
    ds["contact_force_filtered"] = ("time", ff, _at("N", lname))
    sel = (ds.x.values >= xa) & (ds.x.values <= xb)
    if sel.any():
        st = contact_statistics(ff[sel], ds.contact_force.values[sel])
    else:  # the run does not reach the analysis sector: statistics undefined
        st = dict.fromkeys(STAT_NAMES, float("nan"))
    for k in STAT_NAMES:
        ds[k] = ((), st[k], {"units": "%" if k.endswith("percent") else "N"})
    ma, mb = case.simulation.analysis_masts
    up = ds.uplift_steady_arm.sel(mast=(ds.mast >= ma) & (ds.mast <= mb))
    vmax = float(np.nanmax(up.values)) if np.isfinite(up.values).any() else float("nan")
    ds["max_uplift_steady_arm"] = ((), vmax, _at("m", "max uplift at steady arms in the sector"))
    ds.attrs["analysis_sector_m"] = [float(xa), float(xb)]
