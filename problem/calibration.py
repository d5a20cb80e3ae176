"""Global model parameters: the case's pantograph values and contact stiffness as unknowns.

A global parameter acts on the whole record and leaves the modal basis alone (the basis is the
catenary's): a candidate is the same basis with other pantograph matrices. Names (index 0 is
the head, as in the case file's ``[pantograph]`` table):

``mass.0`` ``mass.1`` ``mass.2`` (kg), ``stiffness.0`` .. ``stiffness.2`` (N/m),
``damping.0`` .. ``damping.2`` (N s/m), ``static_force`` (N), ``contact_stiffness`` (N/m).

The optimiser sees each as its relative deviation ``r`` from the case's value ``v0``
(``v = v0 (1 + r)``, dimensionless) with the Gaussian prior N(0, rel^2): ``rel`` is a stated
relative std (:data:`DEFAULT_REL_STD`, or ``NAME:REL``). A case value of zero (a damper the
case leaves out) has no relative deviation and is neither calibrated nor biased.

The speed is not one of them: for a record on time the position is x = v t, so a speed error
is an odometry stretch (the stretch nuisance fits it); for a record on position the speed
changes only the dynamics, and a candidate speed would need its own time grid
(docs/records.md, "Speed and stretch").
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from common.errors import UserError
from fem.case import Case, Pantograph

__all__ = [
    "DEFAULT_REL_STD",
    "GLOBAL_NAMES",
    "GlobalParameter",
    "case_global_value",
    "global_names_of",
    "global_units",
    "parse_calibrate",
    "record_global_value",
    "with_globals",
]

_FIELDS = {"mass": "kg", "stiffness": "N/m", "damping": "N s/m"}
GLOBAL_NAMES: tuple[str, ...] = (
    *(f"{f}.{i}" for f in _FIELDS for i in range(3)),
    "static_force",
    "contact_stiffness",
)
# relative prior std of each kind: what a measuring pantograph's values are known to
DEFAULT_REL_STD = {
    "mass": 0.2,
    "stiffness": 0.2,
    "damping": 0.3,
    "static_force": 0.05,
    "contact_stiffness": 0.3,
}
MAX_REL_STD = 1.0
BOUND_STDS = 4.0  # the optimiser's bounds: this many prior std either side, value kept > 0
FD_STEP_STDS = 0.05  # finite-difference step, in prior std


@dataclass(frozen=True)
class GlobalParameter:
    """A global parameter as the optimiser sees it: a relative deviation with a prior.

    name : one of :data:`GLOBAL_NAMES`; value : the case's value (units :func:`global_units`);
    rel_std : prior std of the relative deviation (1).
    """

    name: str
    value: float
    rel_std: float

    @property
    def lower(self) -> float:
        """Lowest relative deviation (1): -BOUND_STDS std, the value kept above 5 % of itself."""
        return max(-BOUND_STDS * self.rel_std, -0.95)

    @property
    def upper(self) -> float:
        return BOUND_STDS * self.rel_std

    @property
    def fd_step(self) -> float:
        """Finite-difference step of the relative deviation (1)."""
        return FD_STEP_STDS * self.rel_std

    def physical(self, r: float) -> float:
        """The value (its units) of a relative deviation ``r``."""
        return self.value * (1.0 + float(r))

    @property
    def spec(self) -> str:
        """``NAME:REL``, as the command line and a run key write it."""
        return f"{self.name}:{self.rel_std:g}"


def _kind(name: str) -> str:
    return name.split(".")[0]


def global_units(name: str) -> str:
    """Units of a global parameter's value."""
    k = _kind(name)
    return _FIELDS.get(k, "N" if k == "static_force" else "N/m")


def case_global_value(pantograph: Pantograph, name: str) -> float:
    """The value of ``name`` in a pantograph block (its units)."""
    kind = _kind(name)
    if kind in _FIELDS:
        return float(getattr(pantograph, kind)[int(name.split(".")[1])])
    return float(getattr(pantograph, kind))


def record_global_value(case_values: dict, name: str) -> float | None:
    """The value of ``name`` in a record's ``case_values`` (``pantograph.mass`` etc.), or None."""
    kind = _kind(name)
    v = case_values.get(f"pantograph.{kind}")
    if v is None:
        return None
    if kind in _FIELDS:
        try:
            return float(v[int(name.split(".")[1])])
        except (TypeError, IndexError, ValueError):
            return None
    return float(v)


def with_globals(pantograph: Pantograph, values: dict[str, float]) -> Pantograph:
    """``pantograph`` with the values (their units) of the global parameters ``values``."""
    changes: dict = {}
    for name, v in values.items():
        kind = _kind(name)
        if kind in _FIELDS:
            arr = list(changes.get(kind, getattr(pantograph, kind)))
            arr[int(name.split(".")[1])] = float(v)
            changes[kind] = tuple(arr)
        else:
            changes[kind] = float(v)
    return replace(pantograph, **changes)


def global_names_of(case: Case) -> tuple[str, ...]:
    """The global parameters of ``case`` that have a relative deviation (value not zero)."""
    return tuple(n for n in GLOBAL_NAMES if case_global_value(case.pantograph, n) != 0.0)


def parse_calibrate(text, case: Case, source: str = "--calibrate") -> tuple[GlobalParameter, ...]:
    """The global parameters of ``NAME[:REL][,NAME[:REL]...]`` (a string or a list of such
    items) for ``case``; a one-line UserError naming the value and the allowed names for an
    unknown name, a relative std outside (0, 1] or a case value of zero."""
    if text is None:
        return ()
    items = text.split(",") if isinstance(text, str) else [str(t) for t in text]
    allowed = ", ".join(GLOBAL_NAMES)
    out: dict[str, GlobalParameter] = {}
    for item in (t.strip() for t in items):
        if not item:
            continue
        name, _, rel_text = item.partition(":")
        name = name.strip()
        if name == "speed":
            raise UserError(
                f"{source}: speed: not calibrated: on a record on time x = v t makes a speed "
                "error an odometry stretch (the stretch nuisance fits it), on a record on "
                "position it changes only the dynamics (docs/records.md)"
            )
        if name not in GLOBAL_NAMES:
            raise UserError(f"{source}: {name!r}: unknown global parameter (allowed: {allowed})")
        rel = DEFAULT_REL_STD[_kind(name)]
        if rel_text:
            try:
                rel = float(rel_text)
            except ValueError:
                raise UserError(
                    f"{source}: {item!r}: relative std {rel_text!r} is not a number "
                    f"(NAME:REL, REL in (0, {MAX_REL_STD:g}]; allowed names: {allowed})"
                ) from None
        if not (np.isfinite(rel) and 0.0 < rel <= MAX_REL_STD):
            raise UserError(
                f"{source}: {item!r}: relative std must be in (0, {MAX_REL_STD:g}], got {rel:g} "
                f"(allowed names: {allowed})"
            )
        value = case_global_value(case.pantograph, name)
        if value == 0.0:
            raise UserError(
                f"{source}: {name}: the case's value is 0 {global_units(name)}: a relative std "
                "does not move it (allowed here: " + ", ".join(global_names_of(case)) + ")"
            )
        out[name] = GlobalParameter(name, value, float(rel))
    return tuple(out.values())


def calibrated_parameters(base, calibrated: tuple[GlobalParameter, ...], x: float):
    """``base`` (a :class:`inverse.gn.parameters.GNParameters` of the geometry) with the
    relative deviations of ``calibrated`` appended: prior N(0, rel^2), bounds
    :attr:`GlobalParameter.lower`/``upper``, acting on the whole record, span 0, at ``x`` (m,
    the sector start), finite-difference step :attr:`GlobalParameter.fd_step`."""
    from inverse.gn.parameters import GNParameters

    if not calibrated:
        return base
    k = len(calibrated)

    def cat(a, b):
        return np.concatenate([np.asarray(a, float), np.asarray(b, float)])

    return GNParameters(
        (*base.names, *(g.name for g in calibrated)),
        cat(base.lower, [g.lower for g in calibrated]),
        cat(base.upper, [g.upper for g in calibrated]),
        np.concatenate([base.span, np.zeros(k, dtype=int)]),
        cat(base.x, np.full(k, float(x))),
        base.pairs,
        prior_mean=cat(base.prior_mean, np.zeros(k)),
        prior_std=cat(base.prior_std, [g.rel_std for g in calibrated]),
        whole_record=np.concatenate([base.whole_record, np.ones(k, dtype=bool)]),
        fd_step=cat(base.fd_step, [g.fd_step for g in calibrated]),
    )
