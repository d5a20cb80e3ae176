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

import time
import warnings
from collections.abc import Sequence

import numpy as np
import xarray as xr

from fem.dynamic_state import DynamicState
from fem.errors import UserError
from fem.modal_system import basis_rows, batch_member, modal_system
from fem.newmark_kernel import (
    run_modal,
    run_modal_batch,
)
from fem.path_geometry import wire_static_at
from fem.restart import RESTART_REVISION, follow_static_change, initial_contact
from fem.run_settings import RunSettings
from fem.signal import STAT_NAMES, contact_statistics, lowpass
from fem.time_grid import time_grid

__all__ = ["PANTO_DOFS", "RESTART_REVISION", "simulate", "simulate_batch", "simulate_saving"]

PANTO_DOFS = ["head", "upper_frame", "lower_frame"]
DEFAULT_SETTINGS = RunSettings()  # the case's run


def simulate(
    model,
    static,
    basis,
    settings: RunSettings = DEFAULT_SETTINGS,
    *,
    state: DynamicState | xr.Dataset | None = None,
    save_state_at: float | None = None,
    history: xr.Dataset | None = None,
    basis_static=None,
) -> xr.Dataset:
    """Run the pantograph along the catenary and return contact force, uplift and statistics.

    Parameters
    ----------
    model, static, basis : ``fem.model.Model``, ``fem.static.StaticState``, ``ModalBasis``
        (``frequency_hz``, ``dof``, ``shapes``); the basis may be of the nominal geometry.
    settings : speed, modes, time grid, slack, windows and corrections
        (:class:`fem.run_settings.RunSettings`; default: the case's run).
    state : restart from this :class:`DynamicState` (or a result holding ``state_*``); the run
        continues on the same time grid, so with the same static it reproduces the
        uninterrupted run exactly.
    save_state_at : m, save the state at the first step at or past this x (``state_*`` vars).
    history : the result of the run ``state`` came from; its samples up to the restart are
        prepended so filtering and statistics cover the whole run.
    basis_static : the static state the basis was extracted about (default ``static``): its
        K defines the residual flexibility (factorised once when many geometries share one
        basis) and its dropper directions and stiffnesses are what slack removes.

    Returns
    -------
    xarray.Dataset with dims time, wire, panto_dof, mast, dropper (see module doc of
    ``fem.dynamics`` and the ``units``/``long_name`` attributes).
    """
    return _simulate(
        model, [static], basis, settings, batched=False, state=state,
        save_state_at=save_state_at, history=history, basis_static=basis_static,
    )[0]  # fmt: skip


def simulate_saving(
    model,
    static,
    basis,
    settings: RunSettings = DEFAULT_SETTINGS,
    *,
    save_at: Sequence[float],
    basis_static=None,
) -> tuple[xr.Dataset, list[DynamicState]]:
    """:func:`simulate` from the start, saving the state at each of ``save_at`` (m, each the
    first step at or past it) in one run: the result (no ``state_*`` variables) and the states
    in the order of ``save_at``. Each state is, bit for bit, the one :func:`simulate` saves
    with ``save_state_at`` at that position alone (the run goes in segments between the saved
    steps, as a restart continues it), so one run serves the restarts at every position."""
    if len(save_at) == 0:
        raise UserError("simulate_saving: save_at: no position given")
    states: list[DynamicState] = []
    ds = _simulate(
        model, [static], basis, settings, batched=False, state=None,
        save_state_at=[float(x) for x in save_at], history=None, basis_static=basis_static,
        saved_states=states,
    )[0]  # fmt: skip
    return ds, states


def simulate_batch(
    model,
    statics: list,
    basis,
    settings: RunSettings = DEFAULT_SETTINGS,
    *,
    state: DynamicState | xr.Dataset | None = None,
    history: xr.Dataset | None = None,
    basis_static=None,
) -> list[xr.Dataset]:
    """:func:`simulate` for K static states on one basis, advanced together in one batched
    time loop (``fem.newmark_kernel.run_modal_batch``): one result per static state, each as
    its own :func:`simulate` run gives it to rounding (``tests/test_batched_kernel.py``: 1e-9 N
    on the filtered force, equal slack counts). K = 1 runs the batched loop too: a candidate's
    bits are the same in any batch, of any size, at any place (not those of :func:`simulate`,
    whose kernel reduces over the modes in another order).

    The candidates share the basis, ``basis_static`` (required unless K = 1: the dropper rows
    and the residual flexibility must be the batch's), the settings, the time grid and the
    restart ``state`` (each carried over to its own static state); no ``save_state_at``.
    ``wall_time_s`` of each result is the batch's time loop divided by K (s).
    """
    if len(statics) > 1 and basis_static is None:
        raise UserError("simulate_batch: basis_static: needed for a batch of static states")
    return _simulate(
        model, list(statics), basis, settings, batched=True, state=state, save_state_at=None,
        history=history, basis_static=basis_static,
    )  # fmt: skip


def _simulate(
    model,
    statics: list,
    basis,
    rs: RunSettings,
    *,
    batched: bool,
    state: DynamicState | xr.Dataset | None,
    save_state_at: float | Sequence[float] | None,
    history: xr.Dataset | None,
    basis_static,
    saved_states: list | None = None,
) -> list[xr.Dataset]:
    x_start, x_end = rs.x_start, rs.x_end  # None: derived below, per the case
    case = model.case
    sim = case.simulation
    mast_x = case.mast_x
    dt = float(sim.time_step if rs.time_step is None else rs.time_step)
    if not 0.0 < dt < 0.1:
        raise UserError(f"simulate: time_step: must be in (0, 0.1) s, got {dt}")
    f_cut = sim.filter_cutoff_hz
    if dt > 1.0 / (20.0 * f_cut):
        warnings.warn(
            f"time_step {dt} s is coarse for the {f_cut} Hz band (> 1/(20 f_cut) = "
            f"{1 / (20 * f_cut):.3g} s)",
            stacklevel=2,
        )
    v_kmh = float(sim.speed_kmh if rs.speed_kmh is None else rs.speed_kmh)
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
                rs.n_modes,
                rs.slack,
                static_correction=rs.static_correction,
                residual_band=rs.residual_band,
                dropper_correction=rs.dropper_correction,
                basis_static=basis_static,
                float32_rows=rs.float32_rows,
            )
        else:  # a batch member: the first system with this static state's arrays
            sys, geo = batch_member(cands[0][0], model, static, rs.slack)
        xw0 = max(geo.node_x[0], geo.node_x[geo.wire_start[1]])
        xw1 = min(geo.node_x[geo.wire_start[1] - 1], geo.node_x[-1])
        a0, a1 = sim.analysis_masts
        if state is not None:
            if x_start is not None and abs(x_start - state.x_start) > 1e-12:
                raise UserError("simulate: x_start: must equal the restart state's x_start")
            x_start = state.x_start
        if x_end is None:  # the default end, kept inside the wires
            x_end = min(time_grid(case).x_end, xw1 - 1e-6)
        grid = time_grid(case, speed_kmh=v_kmh, time_step=dt, x_start=x_start, x_end=x_end,
                         profile=rs.speed_profile)  # fmt: skip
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
                speed_profile=rs.speed_profile,
            )  # fmt: skip
            # consistent catenary accelerations: the contact forces act from t = 0
            for w in range(2):
                dofs, N = geo.hermite_dofs(w, xs)
                rows = basis_rows(np.asarray(basis.dof, dtype=np.int64), dofs)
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
            if state.speed_profile != rs.speed_profile:
                raise UserError("simulate: state: speed_profile must equal the saved run's")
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
        window_behind=rs.window_behind,
        window_ahead=rs.window_ahead,
        window_sa=rs.window_steady_arm,
        float32_rows=bool(rs.float32_rows),
    )
    t0 = time.perf_counter()
    if not batched:
        sys, geo, pm, state, first = cands[0]
        run_state = state.copy()  # the kernel advances it in place
        at = [] if save_state_at is None else list(np.atleast_1d(save_state_at))
        n_saves = []
        for x_save in at:
            if rs.speed_profile is None:
                n_save = int(np.ceil((x_save - xs) / (v * dt) - 1e-9)) - state.step
            else:  # the first step at or past save_state_at
                n_save = int(np.searchsorted(grid.positions, x_save - 1e-9)) - state.step
            if not 0 < n_save < n_run:
                raise UserError(f"simulate: save_state_at: {x_save} m is outside the run")
            n_saves.append(n_save)
        # the run in segments between the saved steps: the same steps as one run, bit for bit
        outs, states, done = [], {}, 0
        for n_save in sorted(set(n_saves)):
            outs.append(run_modal(sys, run_state, n_save - done, **windows))
            done = n_save
            states[n_save] = run_state.copy()
            states[n_save].wire_static = wire_static_at(geo, states[n_save].x)
        outs.append(run_modal(sys, run_state, n_run - done, **windows))
        if saved_states is not None:
            saved_states.extend(states[n] for n in n_saves)
        saved = states[n_saves[0]] if len(at) == 1 and saved_states is None else None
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
        if rs.slack and len(geo.d_x):
            counts[geo.d_order] = slack_count
        x_steps = xs + v * (steps * dt) if rs.speed_profile is None else grid.positions[steps]
        ds = _build_dataset(model, steps, dt, x_steps, F, Z, WZ, UP, NS, counts, masts)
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
            x_end_m=float(
                xs + v * n_total * dt if rs.speed_profile is None else grid.positions[n_total]
            ),  # fmt: skip
            restart_x_m=float(state.x) if first is None else float("nan"),
            h_ref_m=float(state.h_ref),
            active_set_failures=int(n_fail),
            window_behind_m=rs.window_behind,
            window_ahead_m=rs.window_ahead,
            slack=int(bool(rs.slack)),
            static_correction=int(bool(rs.static_correction)),
            dropper_correction=int(
                bool(rs.static_correction and rs.dropper_correction and rs.slack)
            ),
            residual_band_m=float(rs.residual_band),
            float32_rows=int(bool(rs.float32_rows)),
            basis_fingerprint=str(getattr(basis, "fingerprint", "")),
        )
        if rs.speed_profile is not None:
            ds["speed"] = ("time", np.asarray(rs.speed_profile.speed_at(ds.x.values)),
                           _at("m s-1", "pantograph speed (the run's speed profile)"))  # fmt: skip
            ds.attrs["speed_profile"] = 1
        if saved is not None:
            ds = ds.merge(saved.to_dataset(), combine_attrs="override")
            ds.attrs.update(saved.to_dataset().attrs)
        results.append(ds)
    return results


def _at(units: str, long_name: str = "") -> dict:
    return {"units": units, "long_name": long_name} if long_name else {"units": units}


def _build_dataset(model, steps, dt, x_steps, F, Z, WZ, UP, NS, counts, masts) -> xr.Dataset:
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
            "x": ("time", x_steps, _at("m", "pantograph position")),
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
