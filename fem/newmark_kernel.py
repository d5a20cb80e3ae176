"""Numba kernel: modal Newmark (average acceleration), 3-mass pantograph, contact, slack droppers.

The catenary is linear about its static state in modal coordinates ``q`` (mass-normalised
shapes ``Phi``, rows = stored DOFs): ``q_i'' + c_i q_i' + w_i^2 q_i = phi_i^T f`` with
``c_i = alpha + beta w_i^2`` (Rayleigh). The nonlinear forces act through a few *row vectors*
``psi`` (combinations of rows of ``Phi``):

- contact, one per contact wire w: ``psi_w(x) = sum_a N_a(x) Phi[row_a]``, the cubic Hermite
  beam shape functions of the wire element containing the pantograph at x, on the rows
  ``(uz, beta)`` of its two nodes. Penalty force ``F_w = k_c max(0, z_head - z_wire_w(x))``,
  up on the wire, down on the head.
- slack droppers: ``psi_d = n_d . (Phi[contact end] - Phi[messenger end])`` (``n_d`` the static
  unit vector messenger -> contact end), elongation ``e_d = e_static_d + psi_d . q``. The linear
  model holds the tensile stiffness ``k_d``; when ``e_d < 0`` the generalised correction force
  ``kappa_d e_d psi_d`` with ``kappa_d = (1 - r) k_d`` is added (it is ``-dE/dq`` of the energy
  correction ``-kappa_d e_d^2 / 2``).

Each step eliminates the modal DOFs exactly: Newmark gives ``q_{n+1} = h + g * sum_j psi_j F_j``
(``g_i = 1 / (w_i^2 + 2 c_i / dt + 4 / dt^2)``), so only the small system of contact forces,
active dropper corrections and the 3 pantograph DOFs is solved, by an active-set iteration
repeated until the set is stable: the contact law and the dropper law hold *exactly* at every
step for every monitored dropper.

What is exact and what is windowed
----------------------------------
- Contact (both wires), pantograph and all modes: exact (no truncation beyond the basis).
- Droppers: monitored (exact slack law) when their x lies in ``[x_p - w_behind, x_p + w_ahead]``
  (x_p the pantograph position). A dropper that is slack when it falls behind the window stays
  monitored until it is taut again, so no slack dropper is ever released by the window. Droppers
  outside are assumed taut (linear). Widening the window is the error check (tests and report).
- Steady-arm uplift output: evaluated for steady arms with ``|x_sa - x_p| <= w_sa``, NaN outside.

Per-step cost: O(n_modes * (8 + 5 + n_monitored + n_active + n_sa_window)); one numba call
runs the whole time loop. The step flexibilities of the contact rows (``psi^T diag(g) psi``)
and of the monitored droppers with the contact rows depend only on the elements under the
pantograph: they are assembled from per-element Gram blocks, recomputed when the pantograph
enters a new element (every ~19 steps at 192 km/h, h = 0.5 m), not every step. The bulk of
the time is memory traffic: the rows are read in float32 by default (``float32_rows``).

Code: :func:`run_modal` groups the arrays (``fem.kernel_data``) and calls
``fem.kernel_stages.time_loop``, whose named stages (contact point, dropper window, step
flexibility, predictor, active set, update) document their equations; small dense algebra in
``fem.kernel_algebra``; the state is ``fem.dynamic_state.DynamicState``. The bytes per step and
this machine's bandwidth bound: ``benchmarks/bandwidth.py``, ``docs/readme-kernel.md``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace

import numpy as np

from fem import kernel_data as kd
from fem.dynamic_state import ARRAY_DTYPES, ARRAY_FIELDS, DynamicState
from fem.kernel_stages import predictor_coefficients, time_loop

__all__ = [
    "CANDIDATE_FIELDS",
    "KernelOutput",
    "ModalSystem",
    "candidate_system",
    "initial_state",
    "newmark_coefficients",
    "run_modal",
    "run_modal_batch",
]


def newmark_coefficients(omega2: np.ndarray, cdamp: np.ndarray, dt: float) -> np.ndarray:
    """``g_i = 1 / (w_i^2 + 2 c_i / dt + 4 / dt^2)`` (s^2) of average-acceleration Newmark."""
    return 1.0 / (omega2 + 2.0 * cdamp / dt + 4.0 / dt**2)


_PHI32_CACHE: dict = {}
_PHI32_CACHE_SIZE = 2


def _phi32(Phi: np.ndarray, used: np.ndarray, key: tuple | None) -> np.ndarray:
    """float32 copy of the rows ``used`` of Phi, kept per (basis, rows) when ``key`` is given:
    runs of many geometries on one basis (identification) share it."""
    if key is None:
        return np.ascontiguousarray(Phi[used], dtype=np.float32)
    k = (key, hashlib.sha1(np.ascontiguousarray(used).tobytes()).hexdigest())
    if k not in _PHI32_CACHE:
        while len(_PHI32_CACHE) >= _PHI32_CACHE_SIZE:
            _PHI32_CACHE.pop(next(iter(_PHI32_CACHE)))
        _PHI32_CACHE[k] = np.ascontiguousarray(Phi[used], dtype=np.float32)
    return _PHI32_CACHE[k]


@dataclass
class ModalSystem:
    """Everything the kernel needs, as plain arrays (SI units).

    Attributes
    ----------
    omega2 : (n,) squared circular eigenfrequencies (rad^2/s^2).
    cdamp : (n,) ``alpha + beta w^2`` (1/s).
    Phi : (n_rows, n) mass-normalised shape rows (C order).
    wire_start : (3,) offsets of wires A and B in the node arrays below.
    node_x, node_h : wire node x (m, increasing per wire) and element length to the next node (m).
    row_uz, row_beta : Phi row of each node's uz and beta = dw/ds, -1 if constrained.
    zref_node : reference height (m) of each node; linear along an element (straight wire).
    uz_static, beta_static : static displacement uz (m) and slope beta (-) at each node; the static
        height at x is the linear reference plus the Hermite interpolation of these.
    D : (n_d, n) dropper rows ``psi_d`` (1/sqrt(kg)), droppers sorted by ``d_x`` (C order).
    d_x, kappa, e_s : dropper x (m), ``(1-r) k_d`` (N/m), static elongation (m).
    c_off, act_static : ``-kappa min(e_s, 0)`` (N) and ``e_s < 0`` (uint8): for a dropper
        already slack in the static state the correction is ``kappa (min(e,0) - min(e_s,0))``,
        zero at rest. Such droppers (rare) are monitored like the others; outside the window
        they, too, are linear about the static state.
    rf_ptr, rf_nbr, rf_blk : banded residual flexibility of the contact-wire nodes
        (``fem.residual_flexibility.ResidualFlexibility``; empty: no static correction).
    rdd, rdc_lo, rdc : dropper residual flexibility
        (``fem.residual_flexibility.DropperResidualFlexibility``; None: none).
    sa_row, sa_x : Phi row of the contact-wire uz at each steady arm, and its x (m), sorted.
    pM, pC, pK : pantograph matrices; f_static (N), kc (N/m) (the head height at z = 0 is
        the run's: ``DynamicState.h_ref``).
    """

    omega2: np.ndarray
    cdamp: np.ndarray
    Phi: np.ndarray
    wire_start: np.ndarray
    node_x: np.ndarray
    node_h: np.ndarray
    row_uz: np.ndarray
    row_beta: np.ndarray
    zref_node: np.ndarray
    uz_static: np.ndarray
    beta_static: np.ndarray
    D: np.ndarray
    d_x: np.ndarray
    kappa: np.ndarray
    e_s: np.ndarray
    c_off: np.ndarray
    act_static: np.ndarray
    sa_row: np.ndarray
    sa_x: np.ndarray
    pM: np.ndarray
    pC: np.ndarray
    pK: np.ndarray
    f_static: float
    kc: float
    _gdd_cache: dict | None = None
    _karr_cache: dict | None = None
    rows_key: tuple | None = None  # identifies Phi (basis, modes) for the float32 row cache
    rf_ptr: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    rf_nbr: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    rf_blk: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    rdd: np.ndarray | None = None
    rdc_lo: np.ndarray | None = None
    rdc: np.ndarray | None = None

    def __post_init__(self):
        nd = self.d_x.shape[0]
        if self.rdc_lo is None:
            self.rdc_lo = np.zeros((nd, 2), dtype=np.int64)
        if self.rdc is None:
            self.rdc = np.zeros((nd, 2, 0, 2))

    @property
    def n_modes(self) -> int:
        return int(self.omega2.shape[0])

    def kernel_arrays(self, float32: bool = False) -> tuple[np.ndarray, ...]:
        """(rows, row_uz, row_beta, sa_row, D) as the kernel reads them: with ``float32`` the
        used shape rows (contact wires, steady arms) and D as float32 copies, rows renumbered."""
        if self._karr_cache is None:
            self._karr_cache = {}
        key = bool(float32)
        if key not in self._karr_cache:
            if not float32:
                arr = (self.Phi, self.row_uz, self.row_beta, self.sa_row, self.D)
            else:
                used = np.unique(np.concatenate([self.row_uz, self.row_beta, self.sa_row]))
                used = used[used >= 0]
                if used.size == 0:
                    used = np.zeros(1, dtype=np.int64)

                def remap(r):
                    return np.where(r >= 0, np.searchsorted(used, np.maximum(r, 0)), -1)

                arr = (
                    _phi32(self.Phi, used, self.rows_key),
                    remap(self.row_uz).astype(np.int64),
                    remap(self.row_beta).astype(np.int64),
                    remap(self.sa_row).astype(np.int64),
                    np.ascontiguousarray(self.D, dtype=np.float32),
                )
            self._karr_cache[key] = arr
        return self._karr_cache[key]

    def gdd(self, dt: float, float32: bool = False) -> np.ndarray:
        """Dropper-dropper step flexibility ``D^T diag(g) D`` (m/N) for time step ``dt``
        (of the D the kernel reads), plus the dropper residual flexibility if any."""
        if self._gdd_cache is None:
            self._gdd_cache = {}
        if (dt, float32) not in self._gdd_cache:
            g = newmark_coefficients(self.omega2, self.cdamp, dt)
            D = np.asarray(self.kernel_arrays(float32)[4], dtype=np.float64)
            G = (D * g) @ D.T
            if self.rdd is not None:
                G = G + self.rdd
            self._gdd_cache[dt, float32] = np.ascontiguousarray(G)
        return self._gdd_cache[dt, float32]


@dataclass
class KernelOutput:
    """Per-step outputs of :func:`run_modal` (step k is time ``(step0 + k + 1) dt``)."""

    force: np.ndarray  # (n_steps, 2) N, contact force per wire
    z: np.ndarray  # (n_steps, 3) m, pantograph displacements
    wire_z: np.ndarray  # (n_steps, 2) m, absolute wire height at the contact point
    uplift_sa: np.ndarray  # (n_steps, n_sa) m, dynamic uplift at steady arms (NaN off window)
    n_slack: np.ndarray  # (n_steps,) number of slack monitored droppers
    n_iter: np.ndarray  # (n_steps,) active-set iterations
    n_fail: int  # steps where the active set did not settle within max_iter


def initial_state(
    sys: ModalSystem,
    *,
    time_step: float,
    speed: float,
    x_start: float,
    h_ref: float = 0.0,
    q=None,
    qd=None,
    z=None,
    contact: bool = True,
    speed_profile=None,
) -> DynamicState:
    """A state at step 0 at rest (or with given q, qd, z); accelerations zero (the caller
    makes them consistent with the forces at t = 0). ``time_step`` (s), ``speed`` (m/s),
    ``x_start`` (m), ``speed_profile`` (``fem.speed_profile.SpeedProfile`` or None: constant
    ``speed``): the run's time grid; ``h_ref`` (m): head height at z = 0."""
    n = sys.n_modes
    return DynamicState(
        step=0,
        time_step=float(time_step),
        speed=float(speed),
        x_start=float(x_start),
        h_ref=float(h_ref),
        q=np.zeros(n) if q is None else np.array(q, dtype=float),
        qd=np.zeros(n) if qd is None else np.array(qd, dtype=float),
        qdd=np.zeros(n),
        z=np.zeros(3) if z is None else np.array(z, dtype=float),
        zd=np.zeros(3),
        zdd=np.zeros(3),
        contact=np.array([1, 1] if contact else [0, 0], dtype=np.uint8),
        slack=np.array(sys.act_static, dtype=np.uint8),
        window=np.zeros(2, dtype=np.int64),
        slack_count=np.zeros(sys.d_x.shape[0], dtype=np.int64),
        speed_profile=speed_profile,
    )


def _work_arrays(n_modes: int, n_droppers: int, n_arms: int, wire_start: np.ndarray) -> tuple:
    """Scratch of :func:`fem.kernel_stages.time_loop` (one set per call)."""
    cap = n_droppers + 2
    point = kd.ContactPoint(
        element=np.array(wire_start[:2], dtype=np.int64),
        rows=np.zeros(8, dtype=np.int64),
        weights=np.zeros(8),
        z_static=np.zeros(2),
    )
    flex = kd.StepFlexibility(
        contact=np.zeros((2, 2)),
        dropper_contact=np.zeros((n_droppers, 2)),
        gram=np.zeros((8, 8)),
        gram_element=np.full(2, -1, dtype=np.int64),
        couple=np.zeros((n_droppers, 8)),
        couple_element=np.full((n_droppers, 2), -1, dtype=np.int64),
        residual=np.zeros((2, 2)),
    )
    pred = kd.Predictor(
        h=np.empty(n_modes),
        psi=np.empty((2, n_modes)),
        contact=np.zeros(2),
        dropper=np.zeros(n_droppers),
        panto_free=np.zeros(3),
        panto_gain=np.zeros(3),
        panto_rhs=np.zeros(3),
        gap_free=np.zeros(2),
    )
    active = kd.ActiveSet(
        matrix=np.zeros((cap, cap)),
        rhs=np.zeros(cap),
        force=np.zeros(cap),
        active=np.zeros(cap, dtype=np.uint8),
    )
    update = kd.Update(load=np.empty(n_modes), uplift=np.zeros(n_arms), z_new=np.zeros(3))
    return point, flex, pred, active, update


def _shared_tuples(
    sys: ModalSystem,
    state: DynamicState,
    n_steps: int,
    *,
    pantograph: bool,
    prescribed_force: tuple[float, float],
    window_behind: float,
    window_ahead: float,
    window_sa: float,
    max_iter: int,
    float32_rows: bool,
) -> tuple:
    """(ModalStep, ContactWires, Droppers, SteadyArms, Pantograph, Run) of a run of ``sys``
    from ``state`` (its time grid and ``h_ref``; the static arrays are the system's)."""
    dt = float(state.time_step)
    shapes, row_uz, row_beta, sa_row, dropper_rows = sys.kernel_arrays(float32_rows)
    g = newmark_coefficients(sys.omega2, sys.cdamp, dt)
    c_q, c_qd = predictor_coefficients(g, sys.cdamp, dt)
    modal = kd.ModalStep(g=g, c_q=c_q, c_qd=c_qd)
    wires = kd.ContactWires(
        wire_start=sys.wire_start,
        node_x=sys.node_x,
        node_h=sys.node_h,
        zref=sys.zref_node,
        uz_static=sys.uz_static,
        beta_static=sys.beta_static,
        row_uz=row_uz,
        row_beta=row_beta,
        shapes=shapes,
        rf_ptr=sys.rf_ptr,
        rf_neighbour=sys.rf_nbr,
        rf_block=sys.rf_blk,
    )
    droppers = kd.Droppers(
        rows=dropper_rows,
        flexibility=sys.gdd(dt, bool(float32_rows)),
        x=sys.d_x,
        kappa=sys.kappa,
        elongation_static=sys.e_s,
        force_off=sys.c_off,
        slack_static=sys.act_static,
        rf_contact_lo=sys.rdc_lo,
        rf_contact=sys.rdc,
    )
    arms = kd.SteadyArms(row=sa_row, x=sys.sa_x)
    k_eff = sys.pK + 2.0 / dt * sys.pC + 4.0 / dt**2 * sys.pM
    panto = kd.Pantograph(
        k_eff_inv=np.linalg.inv(k_eff),
        M=sys.pM,
        C=sys.pC,
        static_force=float(sys.f_static),
        kc=float(sys.kc),
        h_ref=float(state.h_ref),
        integrated=bool(pantograph),
        prescribed_force=np.asarray(prescribed_force, dtype=float),
    )
    run = kd.Run(
        dt=dt,
        x=np.ascontiguousarray(state.positions(int(state.step) + int(n_steps))),
        first_step=int(state.step),
        n_steps=int(n_steps),
        window_behind=float(window_behind),
        window_ahead=float(window_ahead),
        window_steady_arm=float(window_sa),
        max_iter=int(max_iter),
    )
    return modal, wires, droppers, arms, panto, run


def _check_path(sys: ModalSystem, run) -> None:
    """Refuse a run whose pantograph leaves a contact wire (ValueError)."""
    x_first, x_last = float(run.x[run.first_step]), float(run.x[run.first_step + run.n_steps])
    for w in range(2):
        nx = sys.node_x[sys.wire_start[w] : sys.wire_start[w + 1]]
        if not (nx[0] <= x_first and x_last < nx[-1]):
            raise ValueError(f"pantograph path [{x_first}, {x_last}] m leaves contact wire {w + 1}")


def run_modal(
    sys: ModalSystem,
    state: DynamicState,
    n_steps: int,
    *,
    pantograph: bool = True,
    prescribed_force: tuple[float, float] = (0.0, 0.0),
    window_behind: float = 20.0,
    window_ahead: float = 20.0,
    window_sa: float = 60.0,
    max_iter: int = 50,
    float32_rows: bool = True,
) -> KernelOutput:
    """Advance ``state`` in place by ``n_steps`` steps of ``state.time_step`` (s).

    The pantograph is where ``state``'s grid puts each step (``DynamicState.positions``: at
    ``x = state.x_start + state.speed * step * state.time_step`` (m) at constant speed).
    With ``pantograph=False`` the contact forces are the constant ``prescribed_force`` (N per
    wire, up on the wire) and the pantograph is not integrated. Accelerations in ``state``
    must be consistent with the forces at its time (zero at rest in the static state).
    Windows in m (see module doc). ``float32_rows``: read the shape rows and dropper rows in
    float32 (default; modal states and sums stay float64; about half the memory traffic per
    step). False: float64 rows. ``state.slack_count`` accumulates the transitions.
    """
    if state.n_modes != sys.n_modes or state.slack.shape[0] != sys.d_x.shape[0]:
        raise ValueError(
            f"state has {state.n_modes} modes and {state.slack.shape[0]} droppers, the system "
            f"{sys.n_modes} and {sys.d_x.shape[0]}"
        )
    modal, wires, droppers, arms, panto, run = _shared_tuples(
        sys, state, n_steps, pantograph=pantograph, prescribed_force=prescribed_force,
        window_behind=window_behind, window_ahead=window_ahead, window_sa=window_sa,
        max_iter=max_iter, float32_rows=float32_rows,
    )  # fmt: skip
    nsa = sys.sa_x.shape[0]
    out = kd.Outputs(
        force=np.zeros((n_steps, 2)),
        z=np.zeros((n_steps, 3)),
        wire_z=np.zeros((n_steps, 2)),
        uplift_sa=np.zeros((n_steps, nsa)),
        n_slack=np.zeros(n_steps, dtype=np.int32),
        n_iter=np.zeros(n_steps, dtype=np.int32),
    )
    _check_path(sys, run)
    arrays = kd.StateArrays(*(getattr(state, name) for name in kd.StateArrays._fields))
    work = _work_arrays(sys.n_modes, sys.d_x.shape[0], nsa, sys.wire_start)
    n_fail = time_loop(modal, wires, droppers, arms, panto, run, arrays, out, work)
    state.step += int(n_steps)
    return KernelOutput(*out, n_fail=int(n_fail))


# the ModalSystem fields a candidate of a batch has of its own (the static state); every other
# field is the basis's and the path's, shared by the batch
CANDIDATE_FIELDS = ("uz_static", "beta_static", "e_s", "c_off", "act_static")
# the shared traffic of the last run_modal_batch call (fem.kernel_data.BatchOutputs.stats)
LAST_BATCH_STATS = np.zeros(5, dtype=np.int64)
_SHARED_ARRAYS = ("omega2", "cdamp", "Phi", "D", "kappa", "d_x", "node_x", "row_uz", "sa_row")


def candidate_system(sys: ModalSystem, **static_arrays) -> ModalSystem:
    """A copy of ``sys`` with a candidate's static arrays (:data:`CANDIDATE_FIELDS`), sharing
    the basis, the rows and their caches with ``sys``: a batch member of ``sys``."""
    bad = set(static_arrays) - set(CANDIDATE_FIELDS)
    if bad:
        raise ValueError(f"candidate_system: not a candidate's field: {sorted(bad)}")
    out = replace(sys, **static_arrays)
    out._karr_cache = sys._karr_cache if sys._karr_cache is not None else {}
    sys._karr_cache = out._karr_cache
    out._gdd_cache = sys._gdd_cache if sys._gdd_cache is not None else {}
    sys._gdd_cache = out._gdd_cache
    return out


def run_modal_batch(
    systems: list[ModalSystem],
    states: list[DynamicState],
    n_steps: int,
    *,
    window_behind: float = 20.0,
    window_ahead: float = 20.0,
    window_sa: float = 60.0,
    max_iter: int = 50,
    float32_rows: bool = True,
) -> list[KernelOutput]:
    """Advance each ``states[c]`` (on ``systems[c]``) in place by ``n_steps`` steps, the K
    candidates together in one pass over the modes per step (``fem.kernel_batch``).

    The systems must share the basis and the path (made by :func:`candidate_system` from one
    system) and differ only in :data:`CANDIDATE_FIELDS`; the states must share the time grid
    (step, time step, speed, x_start) and may differ in everything else. Outputs per candidate
    as :func:`run_modal` gives them; a candidate's bits do not depend on K or its place.
    """
    from fem.kernel_batch import batch_time_loop

    k = len(systems)
    if k == 0 or len(states) != k:
        raise ValueError(f"run_modal_batch: {k} systems and {len(states)} states")
    sys, st0 = systems[0], states[0]
    for c, (s_c, st) in enumerate(zip(systems, states, strict=True)):
        for name in _SHARED_ARRAYS:
            a, b = getattr(s_c, name), getattr(sys, name)
            if a is not b and not np.array_equal(a, b):
                raise ValueError(f"run_modal_batch: candidate {c}: {name} differs from the batch's")
        grid = (st.step, st.time_step, st.speed, st.x_start, st.speed_profile)
        if grid != (st0.step, st0.time_step, st0.speed, st0.x_start, st0.speed_profile):
            raise ValueError(f"run_modal_batch: candidate {c}: another time grid")
        if st.n_modes != sys.n_modes or st.slack.shape[0] != sys.d_x.shape[0]:
            raise ValueError(f"run_modal_batch: candidate {c}: state does not fit the system")
    modal, wires, droppers, arms, panto, run = _shared_tuples(
        sys, st0, n_steps, pantograph=True, prescribed_force=(0.0, 0.0),
        window_behind=window_behind, window_ahead=window_ahead, window_sa=window_sa,
        max_iter=max_iter, float32_rows=float32_rows,
    )  # fmt: skip
    _check_path(sys, run)
    nd, nsa, n = sys.d_x.shape[0], sys.sa_x.shape[0], sys.n_modes

    def stack(name, src):
        return np.ascontiguousarray(np.stack([getattr(o, name) for o in src]))

    per = kd.BatchStatic(
        uz_static=stack("uz_static", systems),
        beta_static=stack("beta_static", systems),
        point_z=np.zeros((k, 2)),
        elongation_static=stack("e_s", systems).reshape(k, nd),
        force_off=stack("c_off", systems).reshape(k, nd),
        slack_static=stack("act_static", systems).astype(np.uint8).reshape(k, nd),
        h_ref=np.array([float(st.h_ref) for st in states]),
    )
    bs = kd.BatchState(
        *(stack(name, states).astype(dtype, copy=False) for name, dtype in ARRAY_DTYPES.items())
    )
    out = kd.BatchOutputs(
        force=np.zeros((k, n_steps, 2)),
        z=np.zeros((k, n_steps, 3)),
        wire_z=np.zeros((k, n_steps, 2)),
        uplift_sa=np.zeros((k, n_steps, nsa)),
        n_slack=np.zeros((k, n_steps), dtype=np.int32),
        n_iter=np.zeros((k, n_steps), dtype=np.int32),
        n_fail=np.zeros(k, dtype=np.int64),
        stats=np.zeros(5, dtype=np.int64),
    )
    cap = nd + 2
    single = _work_arrays(n, nd, nsa, sys.wire_start)
    from fem.kernel_batch import BLOCK, padded

    work = kd.BatchWork(
        *single,
        psi=np.empty((2, n)),
        h=np.zeros(BLOCK),
        load=np.zeros(BLOCK),
        rows=np.zeros((padded(nd), BLOCK)),
        arm_rows=np.zeros((padded(nsa), BLOCK)),
        on=np.zeros((2, k)),
        proj=np.zeros((padded(nd), k)),
        panto=np.zeros((k, 5, 3)),
        forces=np.zeros((k, cap)),
        actives=np.zeros((k, cap), dtype=np.uint8),
        uplift=np.zeros((padded(nsa), k)),
        loaded=np.zeros(max(nd, 1), dtype=np.int64),
        fu=np.zeros((max(nd, 1), k)),
        order=np.arange(nd, dtype=np.int64),
        index=np.zeros((2, cap), dtype=np.int64),
    )
    batch_time_loop(modal, wires, droppers, arms, panto, run, per, bs, out, work)
    LAST_BATCH_STATS[:] = out.stats
    results = []
    for c, st in enumerate(states):
        for name in ARRAY_FIELDS:
            getattr(st, name)[:] = getattr(bs, name)[c]
        st.step += int(n_steps)
        results.append(
            KernelOutput(
                force=out.force[c],
                z=out.z[c],
                wire_z=out.wire_z[c],
                uplift_sa=out.uplift_sa[c],
                n_slack=out.n_slack[c],
                n_iter=out.n_iter[c],
                n_fail=int(out.n_fail[c]),
            )  # fmt: skip
        )
    return results
