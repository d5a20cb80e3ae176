"""The restartable state of a modal run: one type for the kernel, restarts and result files.

A :class:`DynamicState` is what ``fem.newmark_kernel.run_modal`` advances in place and what
``fem.dynamics.simulate`` saves (``save_state_at``) and restarts from (``state=``). In a file it
is the ``state_*`` variables and attributes written by :meth:`DynamicState.to_dataset`; that
format is the one written since restarts exist (no version attribute), so older files load.

The array fields of :class:`DynamicState` are the one list of a state's arrays: their file
dimension, units and dtype are the fields' metadata, and :data:`ARRAY_FIELDS` (their order)
makes the kernel's ``fem.kernel_data.StateArrays`` and ``BatchState``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from fem.errors import UserError
from fem.speed_profile import SpeedProfile, grid_positions

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["ARRAY_DTYPES", "ARRAY_FIELDS", "DynamicState"]

_ATTRS = {"step": int, "time_step": float, "speed": float, "x_start": float, "h_ref": float}


def _array(dim: str, units: str, dtype: type) -> Any:
    """A state array: file variable ``state_<field>`` of dimension ``dim`` and ``units``,
    ``dtype`` in memory."""
    return field(metadata={"dim": dim, "units": units, "dtype": dtype})


@dataclass
class DynamicState:
    """State of a run after ``step`` steps of ``time_step`` (s) from ``x_start`` (m).

    The pantograph is at ``x_start + speed * step * time_step``, or, with a ``speed_profile``
    (``fem.speed_profile``; ``speed`` is then the run's nominal speed), where the profile puts
    it after ``step`` steps from ``x_start``. Arrays (SI units):
    ``q, qd, qdd`` (n_modes,) modal coordinates and their rates (kg^0.5 m, /s, /s^2);
    ``z, zd, zdd`` (3,) pantograph head, upper and lower frame displacements (m, m/s, m/s^2);
    ``contact`` (2,) uint8 contact closed per wire; ``slack`` (n_d,) uint8 dropper slack
    (droppers sorted by x); ``window`` (2,) int64 monitored dropper range [lo, hi);
    ``slack_count`` (n_d,) int64 taut -> slack transitions so far. ``h_ref`` (m) is the
    head height at z = 0 (fixed by the initial contact of the run). ``wire_static`` (2, 2), when
    known: static height (m) and slope (1) of each contact wire at ``x`` in the run that saved
    the state, so a restart on another static state can carry the pantograph over to it
    (``fem.dynamics.follow_static_change``); a state file without it restarts unchanged.
    A restart continues on the saved run's positions: the profile travels with the state.
    """

    step: int
    time_step: float  # s
    speed: float  # m/s
    x_start: float  # m
    h_ref: float  # m
    q: np.ndarray = _array("state_mode", "kg0.5 m", np.float64)
    qd: np.ndarray = _array("state_mode", "kg0.5 m s-1", np.float64)
    qdd: np.ndarray = _array("state_mode", "kg0.5 m s-2", np.float64)
    z: np.ndarray = _array("panto_dof", "m", np.float64)
    zd: np.ndarray = _array("panto_dof", "m s-1", np.float64)
    zdd: np.ndarray = _array("panto_dof", "m s-2", np.float64)
    contact: np.ndarray = _array("wire", "1", np.uint8)
    slack: np.ndarray = _array("state_dropper", "1", np.uint8)
    window: np.ndarray = _array("state_two", "1", np.int64)
    slack_count: np.ndarray = _array("state_dropper", "1", np.int64)
    wire_static: np.ndarray | None = None
    speed_profile: SpeedProfile | None = None

    def __post_init__(self) -> None:
        for name, dtype in ARRAY_DTYPES.items():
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
        if self.speed_profile is None:
            return self.x_start + self.speed * self.time
        return float(self.positions(self.step)[-1])

    @property
    def speed_now(self) -> float:
        """Pantograph speed at :attr:`x` (m/s)."""
        if self.speed_profile is None:
            return self.speed
        return float(self.speed_profile.speed_at(self.x))

    def positions(self, n_end: int) -> np.ndarray:
        """(n_end + 1,) pantograph positions (m) of steps 0..n_end of this run's grid."""
        return grid_positions(self.x_start, self.speed, self.time_step, n_end, self.speed_profile)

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
        if self.speed_profile is not None:
            p = self.speed_profile
            ds["state_profile_x"] = ("state_profile", np.array(p.x), {"units": "m"})
            ds["state_profile_speed"] = ("state_profile", np.array(p.v), {"units": "m s-1"})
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
        if "state_profile_x" in ds:
            kw["speed_profile"] = SpeedProfile.from_arrays(
                ds["state_profile_x"].values, ds["state_profile_speed"].values, source
            )
        state = DynamicState(**kw)
        n_file = ds.attrs.get("state_n_modes", state.n_modes)
        if int(n_file) != state.n_modes:
            raise UserError(
                f"{source}: state_n_modes: {int(n_file)} disagrees with state_q ({state.n_modes})"
            )
        return state


# the arrays of a state in their order (the kernel's ``fem.kernel_data.StateArrays`` and
# ``BatchState`` are made from it), their dtypes, and file variable -> (field, dim, units, dtype)
ARRAY_FIELDS = tuple(f.name for f in fields(DynamicState) if "dtype" in f.metadata)
ARRAY_DTYPES = {f.name: f.metadata["dtype"] for f in fields(DynamicState) if "dtype" in f.metadata}
_VARIABLES = {
    f"state_{f.name}": (f.name, f.metadata["dim"], f.metadata["units"], f.metadata["dtype"])
    for f in fields(DynamicState)
    if "dtype" in f.metadata
}
