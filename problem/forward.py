"""The forward model the inverse layer calls: geometry parameters -> filtered contact force.

This module joins ``fem`` (static solve with PETSc, modal dynamics) to the interface of
``inverse.evaluator`` (``EvalRequest`` -> ``ForwardResult``). The modal basis is extracted
once, for the as-designed catenary, and serves every candidate geometry (geometry enters the
dynamics through the static state only, see DESIGN.md).

Causality restart: a request with ``restart_x`` and the incumbent it modifies restarts the
dynamics from the incumbent's state saved at ``restart_x``; one run of the incumbent saves its
states at every restart position a batch needs (``problem.restart_states``; on MPI ranks, made
once on rank 0 and sent with each rank's share: :meth:`CatenaryForward.shared_state`), and the
candidates of a subproblem, which only change
parameters ahead of ``restart_x``, restart from it, the pantograph carried over to the
candidate's static wire height (``fem.dynamics.follow_static_change``). The candidate's effect
on the force before ``restart_x`` is neglected: that is the approximation of the paper's
causality idea, measured in ``tests/test_dynamics.py`` (0.04-0.1 N RMS 20-50 m before a span
whose droppers are 20 mm longer, for an 8 N effect).

Global parameters (``global_names``, :mod:`problem.calibration`): a request's vector holds the
layout's geometry, then the relative deviation of each global parameter; a candidate runs with
the case's pantograph carrying those values (same basis, other pantograph matrices). A
candidate whose global values differ from its incumbent's never restarts from it.
"""

from __future__ import annotations

import hashlib
import time
from collections import OrderedDict

import numpy as np
import xarray as xr
from mpi4py import MPI

from fem.model import Model
from fem.speed_profile import SpeedProfile
from fem.static import StaticState
from fem.time_grid import time_grid
from inverse.evaluator import EvalRequest, ForwardResult
from inverse.layout import ParameterLayout
from problem.restart_states import RestartBase, RestartStore, history_of, restart_key
from problem.setup import ForwardSetup, init_petsc, shared_setup
from problem.spec import ForwardSpec


class CatenaryForward:
    """``forward(EvalRequest) -> ForwardResult`` on a fixed sample grid ``x_grid`` (m).

    Parameters
    ----------
    setup : shared model, design and basis.
    layout : the variables of the requests (a subset of ``setup.layout_full``).
    x_grid : (n,) positions where the filtered contact force is returned (m).
    base_theta : full-layout values of the parameters that are not variables (m, default 0).
    restart : use the causality restart for requests that carry ``restart_x``.
    comm : communicator of the static solves (one rank: ``MPI.COMM_SELF``).
    survey_points : ``(x, wire, quantity)`` points whose static values go to ``"survey"``.
    global_names : global parameters (:data:`problem.calibration.GLOBAL_NAMES`) whose relative
        deviations follow the geometry in a request's vector (default none).
    speeds_kmh : speeds (km/h) to simulate each candidate at (default: the case speed only).
        The run at the case speed gives ``ForwardResult.force`` and ``"contact_height"``;
        another speed v gives the observables :func:`force_key` (v) and
        :func:`height_key` (v), on its own grid :func:`speed_grid` (v).
    speed_profile : v(x) the runs at the case speed follow (``fem.speed_profile.SpeedProfile``,
        a record's, :func:`record_profile`; the case speed is then the nominal one), for
        reference-matched candidates, incumbents and Jacobian columns alike. None: constant.
    """

    def __init__(
        self,
        setup: ForwardSetup,
        layout: ParameterLayout,
        x_grid: np.ndarray,
        *,
        base_theta: np.ndarray | None = None,
        restart: bool = True,
        comm: MPI.Comm | None = None,
        cache_size: int = 4,
        survey_points: list | tuple = (),
        speeds_kmh: list | tuple | None = None,
        global_names: list | tuple = (),
        speed_profile=None,
    ):
        self.setup = setup
        self.speed_profile = speed_profile
        self.layout = layout
        self.x_grid = np.asarray(x_grid, float)
        full = setup.layout_full
        self.base = full.zeros() if base_theta is None else np.asarray(base_theta, float)
        self.restart = restart
        self.comm = MPI.COMM_SELF if comm is None else comm
        self._restarts = RestartStore(cache_size)
        self.n_incumbent_runs = 0  # runs of an incumbent made here to save restart states
        self._incumbent_static: OrderedDict[bytes, StaticState] = OrderedDict()
        self._cache_size = cache_size
        self.survey_points = [tuple(p) for p in survey_points]
        case_kmh = setup.case.simulation.speed_kmh
        self.speeds_kmh = tuple(
            float(v) for v in (speeds_kmh if speeds_kmh is not None else (case_kmh,))
        )
        self.grids = {v: speed_grid(setup, v) for v in self.speeds_kmh}
        self.n_static = 0
        self.n_simulations = 0
        self.n_restarts = 0
        self.global_names = tuple(str(n) for n in global_names)
        self._models: OrderedDict[bytes, Model] = OrderedDict()

    def full_theta(self, theta: np.ndarray) -> np.ndarray:
        """The full-layout geometry (m) of a request's vector."""
        geo = np.asarray(theta, float)[: len(self.layout)]
        return self.setup.layout_full.embed(self.layout, geo, self.base)

    def globals_of(self, theta: np.ndarray | None) -> np.ndarray | None:
        """The relative deviations (1) of the global parameters in a request's vector."""
        return None if theta is None else np.asarray(theta, float)[len(self.layout) :]

    def model_for(self, g: np.ndarray | None) -> Model:
        """The model whose pantograph carries the global deviations ``g`` (1): the setup's
        model for none or all zero, else the same catenary with another pantograph."""
        if g is None or not np.any(g):
            return self.setup.model
        key = np.ascontiguousarray(g, dtype=float).tobytes()
        model = self._models.get(key)
        if model is None:
            from dataclasses import replace

            from problem.calibration import case_global_value, with_globals

            case = self.setup.case
            values = {
                n: case_global_value(case.pantograph, n) * (1.0 + float(r))
                for n, r in zip(self.global_names, g, strict=True)
            }
            variant = replace(case, pantograph=with_globals(case.pantograph, values))
            model = replace(self.setup.model, case=variant)
            self._models[key] = model
            while len(self._models) > self._cache_size:
                self._models.popitem(last=False)
        self._models.move_to_end(key)
        return model

    def static_state(
        self, theta_full: np.ndarray, incumbent_full: np.ndarray | None = None
    ) -> StaticState:
        """As-built static state. Newton starts from the design, or, for a candidate of an
        incumbent, from the incumbent's static displacement (the incumbent's state itself
        solved from the design and kept per incumbent): the answer never depends on which
        evaluations this process ran before (MPI ranks = serial, bit for bit), and a candidate
        a few millimetres from its incumbent needs about 4 Newton iterations instead of 10."""
        if incumbent_full is None or np.array_equal(incumbent_full, theta_full):
            return self.setup.static_state(theta_full, self.comm)
        start = self._incumbent_state(incumbent_full)
        return self.setup.static_state(theta_full, self.comm, start=start)

    def _incumbent_state(self, incumbent_full: np.ndarray) -> StaticState:
        """The incumbent's static state, solved from the design and kept per incumbent."""
        key = hashlib.sha256(np.ascontiguousarray(incumbent_full, dtype=float).tobytes()).digest()
        start = self._incumbent_static.get(key)
        if start is None:
            start = self.setup.static_state(incumbent_full, self.comm)
            self._incumbent_static[key] = start
            while len(self._incumbent_static) > self._cache_size:
                self._incumbent_static.popitem(last=False)
        self._incumbent_static.move_to_end(key)
        return start

    def column_statics(
        self, thetas_full: list[np.ndarray], incumbent_full: np.ndarray
    ) -> list[StaticState]:
        """Static states of Jacobian columns of one incumbent, solved together with the
        incumbent's factorised tangent (``fem.static.solve_static_batch``: the linearised
        increment, then modified-Newton corrections; a column that stops contracting takes the
        full Newton of :meth:`static_state`). Each is its full solve's equilibrium within
        1e-9 m, and a column's state does not depend on the other columns."""
        from fem.static import solve_static_batch

        start = self._incumbent_state(incumbent_full)
        s = self.setup
        devs = [s.deviations(t) for t in thetas_full]
        return solve_static_batch(s.model, s.design, devs, self.comm, initial=start)

    def run(
        self,
        theta_full: np.ndarray,
        restart_x: float | None = None,
        incumbent_full: np.ndarray | None = None,
        *,
        float64: bool = False,
        static: StaticState | None = None,
        speed_kmh: float | None = None,
        x_end: float | None = None,
        g: np.ndarray | None = None,
        incumbent_g: np.ndarray | None = None,
    ) -> xr.Dataset:
        """Simulate the catenary of ``theta_full`` (at ``speed_kmh``, default the case's) with
        the global deviations ``g`` (1; the incumbent's: ``incumbent_g``).

        With ``restart_x`` and the incumbent the candidate modifies, the run restarts from the
        incumbent's state saved at ``restart_x`` (kept per incumbent, made here if no batch
        prepared or received it: the same bits wherever it is made), so the result is the same
        whichever process runs it. ``x_end`` (m): the candidate's run stops there. Only the
        incumbent's samples before the restart and its state are used.
        """
        from fem.dynamics import simulate

        s = self.setup
        settings = self._settings(speed_kmh, float64, x_end)
        x_start = time_grid(s.case).x_start
        static = self.static_state(theta_full) if static is None else static
        model = self.model_for(g)
        if (
            not self.restart
            or restart_x is None
            or incumbent_full is None
            or restart_x <= x_start + 1.0
            or not _same_globals(g, incumbent_g)
        ):
            return simulate(model, static, s.basis, settings, basis_static=s.nominal)
        base = self._incumbent_run(incumbent_full, restart_x, float64, speed_kmh, g)
        self.n_restarts += 1
        return simulate(model, static, s.basis, settings, state=base.state, history=base.history,
                        basis_static=s.nominal)  # fmt: skip

    def _settings(self, speed_kmh, float64: bool, x_end: float | None):
        """The run settings of a candidate at ``speed_kmh`` (None: the case speed, with the
        forward's speed profile); float64: the exact modal algebra (GN's Jacobian columns)."""
        from fem.run_settings import RunSettings

        return RunSettings(
            speed_kmh=None if speed_kmh is None else float(speed_kmh),
            speed_profile=self.speed_profile if speed_kmh is None else None,
            n_modes=self.setup.n_modes,
            x_end=x_end,
            float32_rows=not float64,
        )

    def _incumbent_run(
        self,
        incumbent_full: np.ndarray,
        restart_x: float,
        float64: bool,
        speed_kmh,
        g: np.ndarray | None = None,
    ) -> RestartBase:
        """The incumbent's state saved at ``restart_x`` and its samples before it (kept per
        incumbent, restart, precision and speed; made here if no batch prepared it)."""
        key = self._key(incumbent_full, restart_x, float64, speed_kmh, g)
        base = self._restarts.get(key)
        if base is None:
            self._save_incumbent(incumbent_full, [restart_x], float64, speed_kmh, g)
            base = self._restarts.get(key)
        return base

    def _save_incumbent(
        self, incumbent_full: np.ndarray, positions: list[float], float64: bool, speed_kmh, g
    ) -> None:
        """One run of the incumbent from the contact start to :data:`BASE_TAIL_M` past the last
        of ``positions`` (m), its state saved at each: the restart bases of all of them."""
        from fem.dynamics import simulate_saving

        s = self.setup
        positions = sorted(set(float(x) for x in positions))
        tail = positions[-1] + BASE_TAIL_M
        settings = self._settings(speed_kmh, float64, tail if tail < self.x_grid[-1] else None)
        inc_static = self.static_state(incumbent_full)  # from the design
        run, states = simulate_saving(self.model_for(g), inc_static, s.basis, settings,
                                      save_at=positions, basis_static=s.nominal)  # fmt: skip
        self.n_incumbent_runs += 1
        hist = history_of(run)
        for x, st in zip(positions, states, strict=True):
            self._restarts.put(self._key(incumbent_full, x, float64, speed_kmh, g),
                               RestartBase(st, hist))  # fmt: skip

    def _restart_needs(self, req: EvalRequest) -> list[tuple]:
        """``(key, incumbent_full, restart_x, float64, speed_kmh, g)`` of each incumbent state
        the request restarts from (one per speed; none for a run from the contact start)."""
        if self.batchable(req):
            f64 = True
        elif (
            not self.restart
            or getattr(req, "static_only", False)
            or req.restart_x is None
            or req.incumbent is None
            or req.restart_x <= time_grid(self.setup.case).x_start + 1.0
            or not _same_globals(self.globals_of(req.theta), self.globals_of(req.incumbent))
        ):
            return []
        else:
            f64 = bool(getattr(req, "jacobian", False))
        inc, g = self.full_theta(req.incumbent), self.globals_of(req.incumbent)
        case_kmh = self.setup.case.simulation.speed_kmh
        out = []
        for v in self.speeds_kmh:
            sp = None if force_key(v, case_kmh) == "force" else v
            x = float(req.restart_x)
            out.append((self._key(inc, x, f64, sp, g), inc, x, f64, sp, g))
        return out

    def prepare_restarts(self, requests: list[EvalRequest]) -> list[bytes]:
        """Make the incumbent states the requests restart from that are not kept yet: one run
        per incumbent, speed and precision for all its restart positions. Returns their keys."""
        needs = {n[0]: n for req in requests for n in self._restart_needs(req)}
        self._restarts.reserve(len(needs))
        runs: dict[bytes, list] = {}
        for key, inc, x, f64, sp, g in needs.values():
            if self._restarts.get(key) is not None:  # kept (and now the most recent)
                continue
            rk = self._key(inc, 0.0, f64, sp, g)
            runs.setdefault(rk, [inc, [], f64, sp, g])[1].append(x)
        for inc, xs, f64, sp, g in runs.values():
            self._save_incumbent(inc, xs, f64, sp, g)
        return list(needs)

    def shared_state(self, requests: list[EvalRequest]) -> dict[bytes, RestartBase]:
        """What the evaluation of ``requests`` shares with other processes: the incumbent
        states they restart from (made here once if not kept), to hand to
        :meth:`receive_shared_state` of the process that evaluates them."""
        keys = self.prepare_restarts(list(requests))
        return self._restarts.share(keys)

    def receive_shared_state(self, shared: dict[bytes, RestartBase]) -> None:
        """Keep the incumbent states another process made (:meth:`shared_state`)."""
        self._restarts.reserve(len(shared))
        for key, base in shared.items():
            self._restarts.put(key, base)

    def batchable(self, req: EvalRequest) -> bool:
        """A Jacobian column restarted from its incumbent: it runs in the batched time loop
        (:meth:`batch`), also alone, so its bits never depend on the batch it came in."""
        return bool(
            self.restart
            and getattr(req, "jacobian", False)
            and not getattr(req, "static_only", False)
            and req.restart_x is not None
            and req.incumbent is not None
            and req.restart_x > time_grid(self.setup.case).x_start + 1.0
            and _same_globals(self.globals_of(req.theta), self.globals_of(req.incumbent))
        )

    def cost_hint(self, req: EvalRequest) -> tuple[bytes | None, float]:
        """``(group, cost)`` of a request for sharing a batch among ranks
        (``inverse.share_plan``): the Jacobian columns of one incumbent, restart point and stop
        point form a group (one batched loop in :meth:`batch`), other requests none; the cost
        is the distance simulated over all speeds (m; a static solve: 1 m)."""
        if getattr(req, "static_only", False):
            return None, 1.0
        x0, x1 = float(self.x_grid[0]), float(self.x_grid[-1])
        start = x0 if not self._restart_needs(req) else float(req.restart_x)
        end = self._stop_end(req.stop_x)
        length = max((x1 if end is None else end) - start, 1.0) * len(self.speeds_kmh)
        return (self._group(req) if self.batchable(req) else None), length

    def _group(self, req: EvalRequest) -> bytes:
        """The key of the batched loop a Jacobian column runs in (incumbent, restart, stop)."""
        h = hashlib.sha256(np.ascontiguousarray(req.incumbent, dtype=float).tobytes())
        h.update(np.float64(req.restart_x).tobytes())
        h.update(np.float64(np.nan if req.stop_x is None else req.stop_x).tobytes())
        return h.digest()

    def batch(self, requests: list[EvalRequest]) -> list[ForwardResult]:
        """Results of ``requests`` in their order. The Jacobian columns (:meth:`batchable`)
        that share an incumbent, a restart point and a stop point run together: their static
        solves one after the other (as :meth:`static_state`), their dynamics in one batched
        time loop per speed (``fem.dynamics.simulate_batch``; each column equals its own run
        to 1e-9 N, and its bits do not depend on the batch). Other requests run one by one."""
        self.prepare_restarts(requests)  # all restart positions of an incumbent in one run
        out: list[ForwardResult | None] = [None] * len(requests)
        groups: dict[bytes, list[int]] = {}
        for j, req in enumerate(requests):
            if not self.batchable(req):
                out[j] = self._single(req)
                continue
            groups.setdefault(self._group(req), []).append(j)
        for idx in groups.values():
            for j, res in zip(idx, self._columns([requests[j] for j in idx]), strict=True):
                out[j] = res
        return out

    def _columns(self, reqs: list[EvalRequest]) -> list[ForwardResult]:
        """Jacobian columns sharing incumbent, restart and stop: one batched loop per speed."""
        from fem.dynamics import simulate_batch

        t0 = time.perf_counter()
        s = self.setup
        inc = self.full_theta(reqs[0].incumbent)
        g = self.globals_of(reqs[0].incumbent)
        statics = self.column_statics([self.full_theta(r.theta) for r in reqs], inc)
        obs: list[dict] = [{} for _ in reqs]
        if self.survey_points:
            from problem.surveys import survey_values

            for o, st in zip(obs, statics, strict=True):
                o["survey"] = survey_values(s.model, st, self.survey_points)
        case_kmh = s.case.simulation.speed_kmh
        x_end = self._stop_end(reqs[0].stop_x)
        stop_x = reqs[0].stop_x
        forces = [np.zeros(0) for _ in reqs]
        sim_wall = 0.0
        for v in self.speeds_kmh:
            at_case = force_key(v, case_kmh) == "force"
            sp = None if at_case else v
            settings = self._settings(sp, True, x_end)
            base = self._incumbent_run(inc, reqs[0].restart_x, True, sp, g)
            runs = simulate_batch(self.model_for(g), statics, s.basis, settings,
                                  state=base.state, history=base.history,
                                  basis_static=s.nominal)  # fmt: skip
            self.n_simulations += len(reqs)
            self.n_restarts += len(reqs)
            sim_wall += sum(float(ds.attrs.get("wall_time_s", 0.0)) for ds in runs)
            grid = self.x_grid if at_case else self.grids[v]
            for c, ds in enumerate(runs):
                f, h = self.force(ds, grid), self.contact_height(ds, grid)
                if x_end is not None:
                    f[grid >= stop_x] = np.nan
                    h[grid >= stop_x] = np.nan
                if at_case:
                    forces[c] = f
                else:
                    obs[c][force_key(v, case_kmh)] = f
                obs[c][height_key(v, case_kmh)] = h
        k = len(reqs)
        wall = (time.perf_counter() - t0) / k
        info = {"restarted": 1, "sim_wall_s": sim_wall / k, "speeds": len(self.speeds_kmh),
                "batch": k}  # fmt: skip
        return [ForwardResult(f, wall, dict(info), o) for f, o in zip(forces, obs, strict=True)]

    def _stop_end(self, stop_x: float | None) -> float | None:
        """m: where a run asked to stop at ``stop_x`` ends (None: at the normal end)."""
        if stop_x is None:
            return None
        end = stop_x + STOP_GUARD_M
        return end if end < float(self.x_grid[-1]) - 1.0 else None

    _key = staticmethod(restart_key)  # incumbent, restart point, precision, speed, globals

    def force(self, ds: xr.Dataset, x_grid: np.ndarray | None = None) -> np.ndarray:
        """Filtered contact force of a run on ``x_grid`` (default: the case speed's, N)."""
        x_grid = self.x_grid if x_grid is None else x_grid
        return np.interp(x_grid, ds.x.values, ds.contact_force_filtered.values)

    def contact_height(self, ds: xr.Dataset, x_grid: np.ndarray | None = None) -> np.ndarray:
        """Height of the contact wire the head touches (the lower one) on ``x_grid`` (m), as a
        measuring pantograph records it."""
        x_grid = self.x_grid if x_grid is None else x_grid
        z = np.min(ds.wire_height_at_contact.values, axis=1)
        return np.interp(x_grid, ds.x.values, z)

    def __call__(self, req: EvalRequest) -> ForwardResult:
        """Static solve, survey values, and (unless ``req.static_only``) the dynamics; a
        Jacobian column (:meth:`batchable`) through the batched loop, as a batch of one."""
        if self.batchable(req):
            return self._columns([req])[0]
        return self._single(req)

    def _single(self, req: EvalRequest) -> ForwardResult:
        """Static solve, survey values, and (unless ``req.static_only``) the dynamics.

        ``req.jacobian`` runs the float64 modal algebra. With ``req.stop_x`` the run stops
        :data:`STOP_GUARD_M` past it (the 20 Hz filter's edge transient stays behind the guard)
        and every sample at or after ``stop_x`` is NaN (the caller takes them from the
        incumbent): a candidate whose effect has decayed a few spans on costs only those spans."""
        t0 = time.perf_counter()
        theta = self.full_theta(req.theta)
        inc = None if req.incumbent is None else self.full_theta(req.incumbent)
        g, inc_g = self.globals_of(req.theta), self.globals_of(req.incumbent)
        if self.batchable(req):  # a Jacobian column: the columns' static solve
            static = self.column_statics([theta], inc)[0]
        else:
            static = self.static_state(theta, inc)
        obs = {}
        if self.survey_points:
            from problem.surveys import survey_values

            obs["survey"] = survey_values(self.setup.model, static, self.survey_points)
        if getattr(req, "static_only", False):
            self.n_static += 1
            return ForwardResult(np.zeros(0), time.perf_counter() - t0, {"static": 1}, obs)
        n_restarts = self.n_restarts
        f64 = bool(getattr(req, "jacobian", False))
        case_kmh = self.setup.case.simulation.speed_kmh
        force = np.zeros(0)
        sim_wall = 0.0
        x_end = self._stop_end(req.stop_x)
        for v in self.speeds_kmh:
            at_case = force_key(v, case_kmh) == "force"
            ds = self.run(theta, req.restart_x, inc, float64=f64, static=static,
                          speed_kmh=None if at_case else v, x_end=x_end, g=g,
                          incumbent_g=inc_g)  # fmt: skip
            self.n_simulations += 1
            sim_wall += float(ds.attrs.get("wall_time_s", 0.0))
            grid = self.x_grid if at_case else self.grids[v]
            f, h = self.force(ds, grid), self.contact_height(ds, grid)
            if x_end is not None:
                f[grid >= req.stop_x] = np.nan
                h[grid >= req.stop_x] = np.nan
            if at_case:
                force = f
            else:
                obs[force_key(v, case_kmh)] = f
            obs[height_key(v, case_kmh)] = h
        info = {
            "restarted": int(self.n_restarts > n_restarts),
            "sim_wall_s": sim_wall,
            "speeds": len(self.speeds_kmh),
        }
        return ForwardResult(force, time.perf_counter() - t0, info, obs)


def record_profile(reference, case) -> list | None:
    """The ``[x (m), v (m/s)]`` knots of a record's speed profile for the forward (None: the
    record's speed is constant): the record's samples without the knots that lie on the line
    of their neighbours, held at the end speeds out to the case's first and last mast (a run
    starts at the contact-start mast, maybe before the record)."""
    if getattr(reference, "profile", None) is None:
        return None
    x, v = reference.profile
    p = SpeedProfile.from_arrays(x, v, reference.source).simplified()
    xs, vs = list(p.x), list(p.v)
    lo, hi = float(case.mast_x[0]) - 1.0, float(case.mast_x[-1]) + 1.0
    if lo < xs[0]:
        xs, vs = [lo, *xs], [vs[0], *vs]
    if hi > xs[-1]:
        xs, vs = [*xs, hi], [*vs, vs[-1]]
    return [xs, vs]


def sample_grid(setup: ForwardSetup) -> np.ndarray:
    """x of the simulation's samples from the contact start to the sector end + 5 m (m)."""
    return time_grid(setup.case).x


def _same_globals(g: np.ndarray | None, incumbent_g: np.ndarray | None) -> bool:
    """Whether a candidate's global deviations are its incumbent's (a restart is valid)."""
    a = np.zeros(0) if g is None else np.asarray(g, float)
    b = np.zeros(0) if incumbent_g is None else np.asarray(incumbent_g, float)
    return a.shape == b.shape and np.array_equal(a, b)


BASE_TAIL_M = 1.0  # m an incumbent's run for restarts goes past its restart point
STOP_GUARD_M = 20.0  # m run past a request's stop_x: the filter's edge transient stays behind

SPEED_TOLERANCE_KMH = 0.5  # km/h: a record within this of a speed is simulated at it


def speed_grid(setup: ForwardSetup, speed_kmh: float) -> np.ndarray:
    """x of the samples of a run at ``speed_kmh`` (km/h; same start, end and time step, m)."""
    return time_grid(setup.case, speed_kmh=float(speed_kmh)).x


def force_key(speed_kmh: float, case_speed_kmh: float) -> str:
    """Observable name of the filtered force at ``speed_kmh``: ``"force"`` at the case speed
    (``ForwardResult.force``), else ``"force@160"`` (km/h)."""
    if abs(float(speed_kmh) - float(case_speed_kmh)) <= SPEED_TOLERANCE_KMH:
        return "force"
    return f"force@{float(speed_kmh):g}"


def height_key(speed_kmh: float, case_speed_kmh: float) -> str:
    """Observable name of the contact height at ``speed_kmh`` (``"contact_height"`` at the case
    speed, else ``"contact_height@160"``)."""
    k = force_key(speed_kmh, case_speed_kmh)
    return "contact_height" if k == "force" else f"contact_height@{k[6:]}"


def make_forward(
    spec: dict,
    names: list[str],
    survey_points: list | None = None,
    speeds_kmh: list | None = None,
    base_theta: list | None = None,
    global_names: list | None = None,
    speed_profile: list | None = None,
) -> CatenaryForward:
    """Forward factory of every rank: the FE forward of ``spec`` (a :class:`ForwardSpec` dict)
    over the parameters ``names`` (and the survey values at ``survey_points``, ``(x, wire,
    quantity)``; runs at each of ``speeds_kmh``, default the case speed; ``base_theta``: the
    full-layout values of the parameters that are not variables, m, default 0; ``global_names``:
    the global parameters whose relative deviations follow the geometry in a request;
    ``speed_profile``: ``[x (m), v (m/s)]`` knots the case-speed runs follow); case, model and
    basis built once per process."""
    from mpi4py import MPI

    fspec = ForwardSpec.from_dict(spec)
    init_petsc(fspec.petsc_options, MPI.COMM_SELF)  # before anything imports PETSc
    setup = shared_setup(fspec)
    layout = setup.layout_full.subset(list(names))
    return CatenaryForward(
        setup, layout, sample_grid(setup), restart=fspec.restart,
        survey_points=survey_points or (), speeds_kmh=speeds_kmh,
        base_theta=None if base_theta is None else np.asarray(base_theta, dtype=float),
        global_names=global_names or (),
        speed_profile=None if speed_profile is None else SpeedProfile.from_arrays(*speed_profile),
    )  # fmt: skip
