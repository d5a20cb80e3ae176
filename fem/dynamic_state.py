"""The restartable state of a modal run: one type for the kernel, restarts and result files.

A :class:`DynamicState` is what ``fem.newmark_kernel.run_modal`` advances in place and what
``fem.dynamics.simulate`` saves (``save_state_at``) and restarts from (``state=``). In a file it
is the ``state_*`` variables and attributes written by :meth:`DynamicState.to_dataset`; that
format is the one written since restarts exist (no version attribute), so older files load.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from fem.errors import UserError

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["ARRAY_FIELDS", "DynamicState"]

# variable name in a file -> (field, dimension, units, dtype in memory)
_VARIABLES = {
    "state_q": ("q", "state_mode", "kg0.5 m", np.float64),
    "state_qd": ("qd", "state_mode", "kg0.5 m s-1", np.float64),
    "state_qdd": ("qdd", "state_mode", "kg0.5 m s-2", np.float64),
    "state_z": ("z", "panto_dof", "m", np.float64),
    "state_zd": ("zd", "panto_dof", "m s-1", np.float64),
    "state_zdd": ("zdd", "panto_dof", "m s-2", np.float64),
    "state_contact": ("contact", "wire", "1", np.uint8),
    "state_slack": ("slack", "state_dropper", "1", np.uint8),
    "state_window": ("window", "state_two", "1", np.int64),
    "state_slack_count": ("slack_count", "state_dropper", "1", np.int64),
}
_ATTRS = {"step": int, "time_step": float, "speed": float, "x_start": float, "h_ref": float}
# the arrays of a state, in the order of the kernel's ``fem.kernel_data.StateArrays`` (made
# from this tuple, so the two lists cannot drift apart)
ARRAY_FIELDS = tuple(name for name, *_rest in _VARIABLES.values())


@dataclass
class DynamicState:
    """State of a run after ``step`` steps of ``time_step`` (s) from ``x_start`` (m).

    The pantograph is at ``x_start + speed * step * time_step``. Arrays (SI units):
    ``q, qd, qdd`` (n_modes,) modal coordinates and their rates (kg^0.5 m, /s, /s^2);
    ``z, zd, zdd`` (3,) pantograph head, upper and lower frame displacements (m, m/s, m/s^2);
    ``contact`` (2,) uint8 contact closed per wire; ``slack`` (n_d,) uint8 dropper slack
    (droppers sorted by x); ``window`` (2,) int64 monitored dropper range [lo, hi);
    ``slack_count`` (n_d,) int64 taut -> slack transitions so far. ``h_ref`` (m) is the
    head height at z = 0 (fixed by the initial contact of the run). ``wire_static`` (2, 2), when
    known: static height (m) and slope (1) of each contact wire at ``x`` in the run that saved
    the state, so a restart on another static state can carry the pantograph over to it
    (``fem.dynamics.follow_static_change``); a state file without it restarts unchanged.
    """

    step: int
    time_step: float  # s
    speed: float  # m/s
    x_start: float  # m
    h_ref: float  # m
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    z: np.ndarray
    zd: np.ndarray
    zdd: np.ndarray
    contact: np.ndarray
    slack: np.ndarray
    window: np.ndarray
    slack_count: np.ndarray
    wire_static: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name, _dim, _units, dtype in _VARIABLES.values():
            setattr(self, name, np.ascontiguousarray(getattr(self, name), dtype=dtype))
        if self.wire_static is not None:
            self.wire_static = np.array(self.wire_static, dtype=np.float64).reshape(2, 2)

    @property
    def n_modes(self) -> int:
        return int(self.q.shape[0])

    @property
    def time(self) -> float:
        """Time since the start of the run (s)."""
        return self.step * self.time_step

    @property
    def x(self) -> float:
        """Pantograph position (m)."""
        return self.x_start + self.speed * self.time

    def copy(self) -> DynamicState:
        """A deep copy (the kernel advances a state in place)."""
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        return DynamicState(
            **{k: v.copy() if isinstance(v, np.ndarray) else v for k, v in kw.items()}
        )

    def to_dataset(self) -> xr.Dataset:
        """The state as ``state_*`` variables and attributes (netCDF-safe)."""
        import xarray as xr

        data = {}
        for var, (name, dim, units, dtype) in _VARIABLES.items():
            a = getattr(self, name)
            data[var] = (dim, a.astype(np.int8) if dtype is np.uint8 else a, {"units": units})
        ds = xr.Dataset(data)
        for k in _ATTRS:
            ds.attrs[f"state_{k}"] = getattr(self, k)
        ds.attrs["state_n_modes"] = self.n_modes
        if self.wire_static is not None:
            ds["state_wire_static"] = (("wire", "state_two"), self.wire_static,
                                       {"units": "m, 1 (height, slope)"})  # fmt: skip
        return ds

    @staticmethod
    def from_dataset(ds: xr.Dataset, source: str = "dataset") -> DynamicState:
        """Read a state written by :meth:`to_dataset` (or a ``simulate`` result holding one).

        ``source`` names the file in error messages.
        """
        if "state_q" not in ds:
            raise UserError(f"{source}: state_q: the file holds no saved dynamic state")
        missing = [v for v in _VARIABLES if v not in ds]
        missing += [f"state_{k}" for k in _ATTRS if f"state_{k}" not in ds.attrs]
        if missing:
            raise UserError(
                f"{source}: {', '.join(missing)}: missing; a dynamic state needs the variables "
                f"{', '.join(_VARIABLES)} and the attributes "
                f"{', '.join('state_' + k for k in _ATTRS)}"
            )
        kw = {name: ds[var].values.copy() for var, (name, *_rest) in _VARIABLES.items()}
        kw.update({k: cast(ds.attrs[f"state_{k}"]) for k, cast in _ATTRS.items()})
        if "state_wire_static" in ds:
            kw["wire_static"] = ds["state_wire_static"].values.copy()
        state = DynamicState(**kw)
        n_file = ds.attrs.get("state_n_modes", state.n_modes)
        if int(n_file) != state.n_modes:
            raise UserError(
                f"{source}: state_n_modes: {int(n_file)} disagrees with state_q ({state.n_modes})"
            )
        return state
