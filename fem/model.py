"""Discretised catenary: DOF map, linear operators, loads and bar data (``discretize``).

``Model`` holds what does not depend on the geometry parameters: the wire beams (elastic +
tension geometric stiffness, consistent mass), the cantilever springs, the point masses
(clamps, dropper and steady-arm masses), gravity and the tension prestress. The bars
(droppers, steady arms) are geometrically exact and evaluated in ``fem.assembly``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse as sp

from fem.case import Case
from fem.elements import (
    beam_uniform_load_local,
    element_frames,
    hermite_weights,
    node_transforms,
    tensioned_beam_local_batch,
)
from fem.mesh import CONTACT_A, CONTACT_B, MESSENGER, Mesh, build_mesh

UX, UY, UZ, BETA, GAMMA = range(5)
# Case fields the catenary's stiffness and mass (hence the modal basis) do not depend on
NOT_CATENARY = ("name", "source", "pantograph", "simulation", "identified_spans")


@dataclass(frozen=True, eq=False)
class Springs:
    """Springs to ground: force k (u - delta) at a DOF (N/m); delta set by geometry (m)."""

    dof: np.ndarray  # (n,) global DOF
    stiffness: np.ndarray  # (n,) N/m
    damping: np.ndarray  # (n,) N s/m
    mast: np.ndarray  # (n,) 1-based mast of the support
    kind: np.ndarray  # (n,) 0 messenger z, 1 messenger y, 2 hinge x, 3 hinge y, 4 hinge z
    steady_arm: np.ndarray  # (n,) steady-arm index for hinge springs, -1 otherwise


@dataclass(frozen=True, eq=False)
class Model:
    """A catenary section discretised for one element size."""

    case: Case
    mesh: Mesh
    element_size: float  # m
    dof: np.ndarray  # (n_nodes, 5) global DOF index or -1 (fixed / absent)
    n_dof: int
    K_linear: sp.csr_matrix  # beams + springs, N/m
    M: sp.csr_matrix  # consistent beam mass + point masses, kg
    f_gravity: np.ndarray  # (n_dof,) N
    f_prestress: np.ndarray  # (n_dof,) internal force of the wire tensions at the reference, N
    springs: Springs
    point_mass: np.ndarray  # (n_nodes,) kg
    dropper_EA: float  # N
    dropper_compression_ratio: float  # -
    steady_arm_EA: float  # N
    steady_arm_length: np.ndarray  # (n_sa,) unstressed = reference length, m

    def translation_dofs(self, nodes: np.ndarray) -> np.ndarray:
        """(len(nodes), 3) global DOFs of ux, uy, uz (-1 where fixed)."""
        return self.dof[np.asarray(nodes)][:, :3]

    def positions(self, u: np.ndarray) -> np.ndarray:
        """(n_nodes, 3) current positions X + u (m) for a displacement vector u."""
        return self.mesh.xyz + gather_translations(self.dof, u)

    def dynamic_dofs(self) -> np.ndarray:
        """Sorted DOFs the dynamics read: contact-wire uz, beta (all nodes), dropper and
        steady-arm end translations."""
        m = self.mesh
        cw = np.concatenate([m.wire_nodes[CONTACT_A], m.wire_nodes[CONTACT_B]])
        rows = [self.dof[cw][:, [UZ, BETA]].ravel()]
        ends = np.concatenate([m.droppers.ravel(), m.steady_arms.ravel()])
        rows.append(self.dof[ends][:, :3].ravel())
        r = np.unique(np.concatenate(rows))
        return r[r >= 0]

    def fingerprint(self) -> str:
        """sha256 of the case's values and the element size (identifies the discretisation and
        the run settings). The file the case was read from (``Case.source``) is left out: the
        same case read from another checkout, or a copy of the file, keys the same."""
        case = asdict(self.case)
        case.pop("source", None)
        blob = json.dumps({"case": case, "h": self.element_size}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()

    def catenary_fingerprint(self) -> str:
        """sha256 of what the catenary's stiffness and mass depend on: the case's values less
        its name, file, pantograph and simulation settings (speed, time step, filter, damping,
        sector), and the element size. The modal basis is keyed by it: a pantograph or a speed
        of another value uses the same basis."""
        case = asdict(self.case)
        for key in NOT_CATENARY:
            case.pop(key, None)
        blob = json.dumps({"case": case, "h": self.element_size}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()


def gather_translations(dof: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(n_nodes, 3) translations from u; fixed DOFs are zero."""
    idx = dof[:, :3]
    out = np.where(idx >= 0, u[np.maximum(idx, 0)], 0.0)
    return out


def _number_dofs(mesh: Mesh) -> tuple[np.ndarray, int]:
    """Number DOFs station by station (wires then the hinges at that mast) for locality."""
    dof = -np.ones((mesh.n_nodes, 5), dtype=np.int64)
    fixed = np.zeros((mesh.n_nodes, 5), dtype=bool)
    fixed[mesh.end_nodes, :3] = True
    hinge_at_station: dict[int, list[int]] = {}
    for (h, reg), _m in zip(mesh.steady_arms, mesh.steady_arm_mast, strict=True):
        hinge_at_station.setdefault(int(reg) // 3, []).append(int(h))
    k = 0
    for i in range(len(mesh.station_x)):
        for node in (3 * i, 3 * i + 1, 3 * i + 2):
            for c in range(5):
                if not fixed[node, c]:
                    dof[node, c] = k
                    k += 1
        for h in hinge_at_station.get(i, []):
            for c in range(3):
                dof[h, c] = k
                k += 1
    return dof, k


def discretize(case: Case, element_size: float | None = None) -> Model:
    """Discretise ``case`` with beam elements of at most ``element_size`` m (case default)."""
    mesh = build_mesh(case, element_size)
    h = case.simulation.element_size if element_size is None else float(element_size)
    dof, n = _number_dofs(mesh)
    g = case.gravity
    rows, cols, kv, mv = [], [], [], []
    f_g = np.zeros(n)
    f_pre = np.zeros(n)

    def scatter_vec(target: np.ndarray, idx: np.ndarray, vals: np.ndarray) -> None:
        ok = idx >= 0
        np.add.at(target, idx[ok], vals[ok])

    wire_props = ((MESSENGER, case.messenger), (CONTACT_A, case.contact), (CONTACT_B, case.contact))
    for w, props in wire_props:
        nodes = mesh.wire_nodes[w]
        R, L = element_frames(mesh.xyz[nodes[:-1]], mesh.xyz[nodes[1:]])
        Kl, Ml = tensioned_beam_local_batch(
            props.EA, props.EI, props.mass_per_length, props.tension, L
        )
        T = node_transforms(R)
        Kg = np.einsum("eji,ejk,ekl->eil", T, Kl, T)
        Mg = np.einsum("eji,ejk,ekl->eil", T, Ml, T)
        idx = np.concatenate([dof[nodes[:-1]], dof[nodes[1:]]], axis=1)  # (ne, 10)
        ii = np.repeat(idx[:, :, None], 10, axis=2)
        jj = np.repeat(idx[:, None, :], 10, axis=1)
        ok = (ii >= 0) & (jj >= 0)
        rows.append(ii[ok])
        cols.append(jj[ok])
        kv.append(Kg[ok])
        mv.append(Mg[ok])
        q_local = R @ np.array([0.0, 0.0, -props.mass_per_length * g])  # (ne, 3)
        f_loc = np.stack([beam_uniform_load_local(q, Le) for q, Le in zip(q_local, L, strict=True)])
        pre = np.zeros((len(L), 10))
        pre[:, 0], pre[:, 5] = -props.tension, props.tension
        scatter_vec(f_g, idx.ravel(), np.einsum("eji,ej->ei", T, f_loc).ravel())
        scatter_vec(f_pre, idx.ravel(), np.einsum("eji,ej->ei", T, pre).ravel())

    # point masses: clamps, half of each dropper (reference length), steady arms
    pm = np.zeros(mesh.n_nodes)
    dr = case.dropper
    d_len = np.linalg.norm(mesh.xyz[mesh.droppers[:, 1]] - mesh.xyz[mesh.droppers[:, 0]], axis=1)
    for end in (0, 1):
        np.add.at(pm, mesh.droppers[:, end], dr.clamp_mass + 0.5 * dr.mass_per_length * d_len)
    sa = case.steady_arm
    sa_len = np.linalg.norm(
        mesh.xyz[mesh.steady_arms[:, 1]] - mesh.xyz[mesh.steady_arms[:, 0]], axis=1
    )
    np.add.at(pm, mesh.steady_arms[:, 0], 0.5 * sa.mass_per_length * sa_len)
    np.add.at(pm, mesh.steady_arms[:, 1], 0.5 * sa.mass_per_length * sa_len + sa.clamp_mass)
    for c in range(3):
        idx = dof[:, c]
        ok = idx >= 0
        rows.append(idx[ok])
        cols.append(idx[ok])
        kv.append(np.zeros(ok.sum()))
        mv.append(pm[ok])
    scatter_vec(f_g, dof[:, UZ], -pm * g)

    # cantilever springs
    sup = case.supports
    s_dof, s_k, s_c, s_m, s_kind, s_arm = [], [], [], [], [], []
    for node, mast in zip(mesh.messenger_supports, mesh.messenger_support_mast, strict=True):
        for comp, k, kd in ((UZ, sup.messenger_stiffness_z, 0), (UY, sup.messenger_stiffness_y, 1)):
            s_dof.append(dof[node, comp])
            s_k.append(k)
            s_c.append(sup.messenger_damping)
            s_m.append(mast)
            s_kind.append(kd)
            s_arm.append(-1)
    for j, ((hinge, _reg), mast) in enumerate(
        zip(mesh.steady_arms, mesh.steady_arm_mast, strict=True)
    ):
        for comp, k, kd in (
            (UX, sup.steady_arm_stiffness_x, 2),
            (UY, sup.steady_arm_stiffness_y, 3),
            (UZ, sup.steady_arm_stiffness_z, 4),
        ):
            s_dof.append(dof[hinge, comp])
            s_k.append(k)
            s_c.append(sup.steady_arm_damping)
            s_m.append(mast)
            s_kind.append(kd)
            s_arm.append(j)
    springs = Springs(
        dof=np.array(s_dof, dtype=np.int64),
        stiffness=np.array(s_k, float),
        damping=np.array(s_c, float),
        mast=np.array(s_m, dtype=np.int64),
        kind=np.array(s_kind, dtype=np.int64),
        steady_arm=np.array(s_arm, dtype=np.int64),
    )
    rows.append(springs.dof)
    cols.append(springs.dof)
    kv.append(springs.stiffness)
    mv.append(np.zeros(len(springs.dof)))

    r = np.concatenate(rows)
    c = np.concatenate(cols)
    K = sp.coo_matrix((np.concatenate(kv), (r, c)), shape=(n, n)).tocsr()
    M = sp.coo_matrix((np.concatenate(mv), (r, c)), shape=(n, n)).tocsr()
    K.sum_duplicates()
    M.sum_duplicates()
    return Model(
        case=case,
        mesh=mesh,
        element_size=h,
        dof=dof,
        n_dof=n,
        K_linear=K,
        M=M,
        f_gravity=f_g,
        f_prestress=f_pre,
        springs=springs,
        point_mass=pm,
        dropper_EA=dr.EA,
        dropper_compression_ratio=dr.compression_ratio,
        steady_arm_EA=sa.EA,
        steady_arm_length=sa_len,
    )


def wire_path(model: Model, u: np.ndarray, wire: int) -> tuple[np.ndarray, ...]:
    """Per node of ``wire`` (mesh order, x increasing) in the displacement ``u``.

    Returns x (m), 3-D chord length to the next node (m, 0 at the last node), reference
    height (m), vertical displacement uz (m) and its slope beta (-), 0 at fixed DOFs.
    """
    nodes = np.asarray(model.mesh.wire_nodes[wire])
    xyz = model.mesh.xyz[nodes]
    h = np.append(np.linalg.norm(np.diff(xyz, axis=0), axis=1), 0.0)
    a, b = model.dof[nodes, UZ], model.dof[nodes, BETA]
    uz = np.where(a >= 0, u[np.maximum(a, 0)], 0.0)
    beta = np.where(b >= 0, u[np.maximum(b, 0)], 0.0)
    return xyz[:, 0], h, xyz[:, 2], uz, beta


def hermite_height(
    node_x: np.ndarray,
    node_h: np.ndarray,
    zref: np.ndarray,
    uz: np.ndarray,
    beta: np.ndarray,
    x: float,
) -> float:
    """Height (m) of a wire at x (m) from its node arrays (:func:`wire_path`): the reference
    line linear between nodes plus the displacement, cubic Hermite on the 3-D chord length."""
    k = int(np.clip(np.searchsorted(node_x, x, side="right") - 1, 0, len(node_x) - 2))
    xi = (x - node_x[k]) / (node_x[k + 1] - node_x[k])
    N = hermite_weights(xi, node_h[k])
    v = np.array([uz[k], beta[k], uz[k + 1], beta[k + 1]])
    return float((1 - xi) * zref[k] + xi * zref[k + 1] + N @ v)


def wire_height_at(model: Model, u: np.ndarray, wire: int, x: np.ndarray) -> np.ndarray:
    """(n,) height (m) of ``wire`` at track positions x (m) in ``u`` (:func:`hermite_height`,
    the forward's static wire height)."""
    path = wire_path(model, u, wire)
    return np.array([hermite_height(*path, xk) for xk in np.atleast_1d(np.asarray(x, float))])
