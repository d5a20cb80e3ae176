"""The arrays of the modal time loop, grouped by what they describe (numba named tuples).

Named tuples cost nothing in numba (a struct of array descriptors, passed and unpacked at
compile time); they carry no methods. ``fem.newmark_kernel.run_modal`` builds them from a
``ModalSystem`` and a ``DynamicState``; ``fem.kernel_stages`` reads them. Units SI; "rows" are
modal row vectors (one value per mode), float32 or float64 as the run asks.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fem.dynamic_state import ARRAY_FIELDS

__all__ = [
    "ActiveSet",
    "BatchOutputs",
    "BatchState",
    "BatchStatic",
    "BatchWork",
    "ContactPoint",
    "ContactWires",
    "Droppers",
    "ModalStep",
    "Outputs",
    "Pantograph",
    "Predictor",
    "Run",
    "StateArrays",
    "StepFlexibility",
    "SteadyArms",
    "Update",
]


class ModalStep(NamedTuple):
    """Per-mode coefficients of one average-acceleration Newmark step of ``dt``.

    ``g = 1 / (w^2 + 2 c / dt + 4 / dt^2)`` (s^2) is the step flexibility of a mode;
    the predictor is ``h = c_q q + c_qd qd + g qdd`` with ``c_q = g (4/dt^2 + 2 c/dt)`` (-)
    and ``c_qd = g (4/dt + c)`` (s).
    """

    g: np.ndarray
    c_q: np.ndarray
    c_qd: np.ndarray


class Run(NamedTuple):
    """Time grid and windows: step k of this call is at time ``(first_step + k + 1) dt``.

    dt (s); x (m): the pantograph position of every step of the run's grid from step 0 (at
    least ``first_step + n_steps + 1``; ``fem.time_grid.TimeGrid.positions``); first_step,
    n_steps;
    window_behind, window_ahead (m): droppers monitored in ``[x - behind, x + ahead]``;
    window_steady_arm (m): steady arms with ``|x_sa - x| <= window`` report uplift;
    max_iter: active-set iterations per step before the step counts as failed.
    """

    dt: float
    x: np.ndarray
    first_step: int
    n_steps: int
    window_behind: float
    window_ahead: float
    window_steady_arm: float
    max_iter: int


class ContactWires(NamedTuple):
    """The two contact wires along the path and their shape rows.

    wire_start (3,): offsets of wire A and wire B in the node arrays. Per node:
    node_x (m, increasing per wire), node_h (m, element length to the next node),
    zref (m, reference height, linear along an element), uz_static (m) and beta_static (-)
    (static uz and beta, Hermite-interpolated), row_uz and row_beta (row in ``shapes`` of the
    node's uz and beta, -1 if fixed). shapes (n_rows, n): mass-normalised shape rows
    (1/sqrt(kg)). rf_ptr, rf_neighbour, rf_block: banded residual flexibility of the
    truncated modes between wire nodes (m/N; ``rf_ptr`` of length 1: none).
    """

    wire_start: np.ndarray
    node_x: np.ndarray
    node_h: np.ndarray
    zref: np.ndarray
    uz_static: np.ndarray
    beta_static: np.ndarray
    row_uz: np.ndarray
    row_beta: np.ndarray
    shapes: np.ndarray
    rf_ptr: np.ndarray
    rf_neighbour: np.ndarray
    rf_block: np.ndarray


class Droppers(NamedTuple):
    """Droppers sorted by x, with their slack law.

    rows (n_d, n): ``psi_d = n_d . (Phi[contact end] - Phi[messenger end])`` (1/sqrt(kg));
    flexibility (n_d, n_d): ``psi^T diag(g) psi`` plus their residual flexibility (m/N);
    x (m); kappa (N/m): ``(1 - r) k_d``, the stiffness slack removes; elongation_static (m);
    force_off (N): the correction force while taut, ``-kappa min(e_static, 0)``;
    slack_static (uint8): slack in the static state; rf_contact_lo (n_d, 2), rf_contact
    (n_d, 2, width, 2): residual flexibility dropper <-> contact-wire nodes (m/N; width 0:
    none).
    """

    rows: np.ndarray
    flexibility: np.ndarray
    x: np.ndarray
    kappa: np.ndarray
    elongation_static: np.ndarray
    force_off: np.ndarray
    slack_static: np.ndarray
    rf_contact_lo: np.ndarray
    rf_contact: np.ndarray


class SteadyArms(NamedTuple):
    """Steady arms sorted by x: row in ``ContactWires.shapes`` of the wire uz there, x (m)."""

    row: np.ndarray
    x: np.ndarray


class Pantograph(NamedTuple):
    """3-mass pantograph (head, upper frame, lower frame) and the contact penalty.

    k_eff_inv (3, 3): ``(K + 2 C / dt + 4 M / dt^2)^-1`` (m/N); M (kg), C (N s/m);
    static_force (N, on the lower frame); kc (N/m) contact stiffness; h_ref (m): head
    height at z = 0; integrated: False for a prescribed constant contact force
    ``prescribed_force`` (2,) N per wire (moving-load tests).
    """

    k_eff_inv: np.ndarray
    M: np.ndarray
    C: np.ndarray
    static_force: float
    kc: float
    h_ref: float
    integrated: bool
    prescribed_force: np.ndarray


# The arrays of a ``fem.dynamic_state.DynamicState``, advanced in place: one field per name
# of ``fem.dynamic_state.ARRAY_FIELDS`` (q, qd, qdd, z, zd, zdd, contact, slack, window,
# slack_count), generated from it.
StateArrays = NamedTuple("StateArrays", [(name, np.ndarray) for name in ARRAY_FIELDS])
StateArrays.__doc__ = "The arrays of a ``fem.dynamic_state.DynamicState``, advanced in place."


class Outputs(NamedTuple):
    """Per-step outputs, written by the loop (see ``fem.newmark_kernel.KernelOutput``)."""

    force: np.ndarray
    z: np.ndarray
    wire_z: np.ndarray
    uplift_sa: np.ndarray
    n_slack: np.ndarray
    n_iter: np.ndarray


# ---- per-step work arrays (allocated once per call by ``fem.newmark_kernel.run_modal``)


class ContactPoint(NamedTuple):
    """Where the pantograph is: per wire the element (node index of its left node), the 8
    shape rows (uz, beta of both nodes, wire A then B; fixed DOFs: row 0, weight 0), their
    Hermite weights (-, m for beta), and the static wire height there (m)."""

    element: np.ndarray  # (2,) int64
    rows: np.ndarray  # (8,) int64
    weights: np.ndarray  # (8,)
    z_static: np.ndarray  # (2,) m


class StepFlexibility(NamedTuple):
    """Step flexibilities (m/N): force on one row -> displacement on another after the step.

    contact (2, 2): between the contact points (``psi_w^T diag(g) psi_w'``, plus the residual
    flexibility); dropper_contact (n_d, 2): monitored dropper k (index in the window) <->
    contact point w. Caches: gram (8, 8) of the 8 contact rows for the elements in
    gram_element (2,); couple (n_d, 8) dropper <-> the 4 rows of each wire, for the elements in
    couple_element (n_d, 2); residual (2, 2) scratch.
    """

    contact: np.ndarray
    dropper_contact: np.ndarray
    gram: np.ndarray
    gram_element: np.ndarray
    couple: np.ndarray
    couple_element: np.ndarray
    residual: np.ndarray


class Predictor(NamedTuple):
    """The step without the unknown forces: modal predictor h (n,) (kg^0.5 m), the contact row
    vectors psi (2, n) (1/sqrt(kg)), their projections psi_w . h (2,) (m), the monitored
    droppers' d_k . h (n_d,) (m); pantograph head ``z_head = free + gain * (F_A + F_B)``:
    free (3,) (m), gain (3,) (m/N), rhs (3,) scratch (N); the head-wire gaps (2,) (m) without
    the new forces, ``h_ref + free_0 - z_static_w - psi_w . h``."""

    h: np.ndarray
    psi: np.ndarray
    contact: np.ndarray
    dropper: np.ndarray
    panto_free: np.ndarray
    panto_gain: np.ndarray
    panto_rhs: np.ndarray
    gap_free: np.ndarray


class ActiveSet(NamedTuple):
    """The small system of unknowns (contact A, contact B, monitored droppers): matrix, rhs,
    force (N: contact forces, then dropper correction forces), active (uint8)."""

    matrix: np.ndarray
    rhs: np.ndarray
    force: np.ndarray
    active: np.ndarray


class Update(NamedTuple):
    """Scratch of the update: generalised load (n,) (N/sqrt(kg)), steady-arm uplift (n_sa,)
    (m), new pantograph displacements (3,) (m)."""

    load: np.ndarray
    uplift: np.ndarray
    z_new: np.ndarray


# ---- the batched loop (``fem.kernel_batch``): K candidates over one basis


class BatchStatic(NamedTuple):
    """Each candidate's static arrays (row c = candidate c): uz_static, beta_static (K, nodes)
    static uz (m) and beta (-) at the wire nodes; point_z (K, 2) scratch, the static height at
    the contact point (m); elongation_static, force_off, slack_static (K, n_d) as in
    :class:`Droppers`; h_ref (K,) head height at z = 0 (m)."""

    uz_static: np.ndarray
    beta_static: np.ndarray
    point_z: np.ndarray
    elongation_static: np.ndarray
    force_off: np.ndarray
    slack_static: np.ndarray
    h_ref: np.ndarray


# The dynamic states of K candidates: the fields of StateArrays, each with a leading candidate
# axis (row c: candidate c's array; q, qd, qdd (K, n); z, zd, zdd (K, 3); contact (K, 2);
# slack, slack_count (K, n_d); window (K, 2)), generated from the same list.
BatchState = NamedTuple("BatchState", [(name, np.ndarray) for name in ARRAY_FIELDS])
BatchState.__doc__ = "The arrays of K ``fem.dynamic_state.DynamicState``, row c candidate c."


class BatchOutputs(NamedTuple):
    """:class:`Outputs` with a leading candidate axis, n_fail (K,) failed steps, and stats
    (5,) int64 of the shared traffic: steps, then summed over them the dropper rows projected
    (the union window), the dropper rows loaded in the update, the steady-arm rows read, and
    the Gram-sum updates (a new element under the pantograph)."""

    force: np.ndarray
    z: np.ndarray
    wire_z: np.ndarray
    uplift_sa: np.ndarray
    n_slack: np.ndarray
    n_iter: np.ndarray
    n_fail: np.ndarray
    stats: np.ndarray


class BatchWork(NamedTuple):
    """Scratch of the batched loop: the single run's (point, flex, pred, active, update; shared
    or refilled per candidate) and the batch's: psi (2, n) contact rows; h, load (B,) one
    candidate's predictor and load on a block of B modes; rows (n_d, B), arm_rows (n_sa, B)
    the block of the dropper and steady-arm rows; on (2, K) contact projections; proj (n_d, K)
    dropper projections; panto (K, 5, 3) per candidate pantograph free, gain, rhs, gaps and
    projections; forces, actives (K, n_d + 2); uplift (n_sa, K); loaded (n_d,) int64 and
    fu (n_d, K): the loaded dropper rows and their forces; order (n_d,) int64 the dropper
    numbers 0 .. n_d - 1; index (2, n_d + 2) int64 the active-set solve's unknowns. Row
    scratches (rows, arm_rows, proj, uplift) hold whole groups of rows
    (``fem.kernel_batch.padded``)."""

    point: ContactPoint
    flex: StepFlexibility
    pred: Predictor
    active: ActiveSet
    update: Update
    psi: np.ndarray
    h: np.ndarray
    load: np.ndarray
    rows: np.ndarray
    arm_rows: np.ndarray
    on: np.ndarray
    proj: np.ndarray
    panto: np.ndarray
    forces: np.ndarray
    actives: np.ndarray
    uplift: np.ndarray
    loaded: np.ndarray
    fu: np.ndarray
    order: np.ndarray
    index: np.ndarray
