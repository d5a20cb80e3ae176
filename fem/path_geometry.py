"""The geometry the dynamics read: the contact-wire path with its static heights, the droppers
and the steady arms, in global DOF numbers (independent of the modal basis)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fem.elements import hermite_weights
from fem.model import hermite_height

__all__ = ["PathGeometry", "SLOPE_STEP_M", "path_geometry", "wire_static_at"]

UZ, BETA = 2, 3


@dataclass(frozen=True, eq=False)
class PathGeometry:
    """Geometry the dynamics read, in global DOF numbers (independent of the modal basis).

    Attributes
    ----------
    wire_start : (3,) offsets of wire A and wire B in the node arrays.
    node_x, node_h, zref_node : node x (m), element length to the next node (m), reference z (m).
    dof_uz, dof_beta : global DOF of uz / beta per node (-1 fixed).
    uz_static, beta_static : static uz (m) and beta (-) per node.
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
    uz_static: np.ndarray
    beta_static: np.ndarray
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
        """Static absolute height (m) of contact wire ``w`` (0 | 1) at x (m): the surveys'
        arithmetic (:func:`fem.model.hermite_height`) on this wire's node arrays."""
        lo, hi = self.wire_start[w], self.wire_start[w + 1]
        return hermite_height(
            self.node_x[lo:hi], self.node_h[lo:hi], self.zref_node[lo:hi], self.uz_static[lo:hi],
            self.beta_static[lo:hi], x,
        )  # fmt: skip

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
        uz_static=np.concatenate(us),
        beta_static=np.concatenate(bs),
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
