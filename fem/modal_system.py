"""The modal system of a run: the basis rows the kernel reads, the residual flexibility of the
contact and of the droppers (computed once per basis and static state, cached in memory and on
disk), and a candidate geometry as a member of a batch sharing one basis."""

from __future__ import annotations

import hashlib
import warnings

import numpy as np

from fem.assembly import linearised_operators
from fem.errors import UserError
from fem.newmark_kernel import (
    CANDIDATE_FIELDS,
    ModalSystem,
    candidate_system,
)
from fem.pantograph import pantograph_matrices
from fem.path_geometry import PathGeometry, path_geometry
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

__all__ = ["basis_key", "contact_residual_flexibility", "modal_system", "residual_flexibility_key"]


def basis_rows(basis_dof: np.ndarray, dofs: np.ndarray) -> np.ndarray:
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
    rc = basis_rows(bdof, geo.d_dof_c.ravel()).reshape(geo.d_dof_c.shape)
    rm = basis_rows(bdof, geo.d_dof_m.ravel()).reshape(geo.d_dof_m.shape)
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
    provenance, else its u and dropper lengths), the catenary's discretisation (not the
    pantograph: a candidate with other pantograph values shares it) and the band."""
    provenance = getattr(static, "provenance", "")
    blob = repr(
        (
            RF_FORMAT,
            model.catenary_fingerprint(),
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
        model.catenary_fingerprint(),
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
    r = basis_rows(bdof, node_dofs.ravel()).reshape(node_dofs.shape)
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
    rb = basis_rows(bdof, np.flatnonzero(np.any(B != 0, axis=1)))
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
    row_uz = basis_rows(bdof, geo.dof_uz)
    row_beta = basis_rows(bdof, geo.dof_beta)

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
        uz_static=geo.uz_static,
        beta_static=geo.beta_static,
        D=D,
        d_x=np.ascontiguousarray(d_x),
        kappa=np.ascontiguousarray(kappa),
        e_s=np.ascontiguousarray(e_s),
        c_off=-kappa * np.minimum(e_s, 0.0),
        act_static=act_static,
        sa_row=basis_rows(bdof, geo.sa_dof),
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


def batch_member(shared: ModalSystem, model, static, slack: bool) -> tuple:
    """The kernel system of ``static`` as a batch member of ``shared`` (same basis, rows,
    ``basis_static``): its own static wire heights and dropper elongations, computed as
    :func:`modal_system` computes them; and its :class:`PathGeometry`."""
    geo = path_geometry(model, static)
    if slack and len(geo.d_x):
        e_s = geo.e_s
    else:
        e_s = np.zeros(0)
    arrays = dict(
        uz_static=geo.uz_static,
        beta_static=geo.beta_static,
        e_s=np.ascontiguousarray(e_s),
        c_off=-shared.kappa * np.minimum(e_s, 0.0),
        act_static=(e_s < 0.0).astype(np.uint8),
    )
    assert set(arrays) == set(CANDIDATE_FIELDS)
    return candidate_system(shared, **arrays), geo
