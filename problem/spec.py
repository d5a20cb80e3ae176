"""What to build, as data: the forward model spec and the identification problem spec.

Both are frozen and round-trip through JSON (Prefect parameters, MPI factories, journal keys),
so the CLI, the flows, the MPI workers and the benchmarks build the same model from the same
object. Paths are kept as given; relative paths resolve against the working directory of the
process that builds.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from common.errors import UserError

__all__ = [
    "DEFAULT_F_MAX_HZ",
    "ForwardSpec",
    "IdentificationSpec",
    "Observation",
    "default_cache_dir",
]

DEFAULT_F_MAX_HZ = 60.0  # Hz; modes kept for the 20 Hz band (docs/performance.md)
OBSERVATION_KINDS = ("force", "survey")


def default_cache_dir() -> str:
    """``$CATENARY_CACHE_DIR``, else ``~/.cache/catenary``: where modal bases are cached."""
    return os.environ.get("CATENARY_CACHE_DIR", str(Path.home() / ".cache" / "catenary"))


@dataclass(frozen=True)
class Observation:
    """One data set of an identification.

    kind : 'force' (a contact-force record: netCDF or CSV) or 'survey' (static wire positions).
    path : the file.
    speed_kmh : speed of a force record that does not store one (km/h), else None.
    std : noise std of the observation (N raw for force, m for a survey), None = from the file
        or the default.
    """

    kind: str
    path: str
    speed_kmh: float | None = None
    std: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in OBSERVATION_KINDS:
            raise UserError(
                f"observation: kind: must be one of {', '.join(OBSERVATION_KINDS)}, "
                f"got {self.kind!r}"
            )


@dataclass(frozen=True)
class ForwardSpec:
    """Which forward model to build: case, discretisation, modes, cache and PETSc options.

    case : built-in case name (``ca220``, ``ca220-small``, ...) or a TOML case file.
    element_size : beam element length (m), None = the case's.
    n_modes, f_max : the modal basis: a number of modes, or all modes below ``f_max`` (Hz);
        both None = below :data:`DEFAULT_F_MAX_HZ`.
    cache_dir : modal-basis cache folder, None = no cache (the basis is solved every time).
    modes_file : a basis file from ``catenary modes`` to use instead of solving.
    restart : identification candidates restart from a saved state (causality).
    petsc_options : extra PETSc options (``-static_ksp_type gmres`` ...) for every rank.
    """

    case: str
    element_size: float | None = None
    n_modes: int | None = None
    f_max: float | None = None
    cache_dir: str | None = None
    modes_file: str | None = None
    restart: bool = True
    petsc_options: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.n_modes is not None and self.f_max is not None:
            raise UserError("modes: give --n-modes or --f-max, not both")
        if self.n_modes is not None and int(self.n_modes) < 1:
            raise UserError(f"--n-modes: must be >= 1, got {self.n_modes}")
        if self.f_max is not None and not float(self.f_max) > 0:
            raise UserError(f"--f-max: must be > 0 Hz, got {self.f_max}")
        if self.element_size is not None and not float(self.element_size) > 0:
            raise UserError(f"--element-size: must be > 0 m, got {self.element_size}")
        object.__setattr__(self, "petsc_options", tuple(str(o) for o in self.petsc_options))

    @property
    def mode_request(self) -> dict:
        """Keyword arguments of :func:`fem.modal_basis.compute_modal_basis` (n_modes, f_max)."""
        if self.n_modes is None and self.f_max is None:
            return {"n_modes": None, "f_max": DEFAULT_F_MAX_HZ}
        return {"n_modes": self.n_modes, "f_max": self.f_max}

    @property
    def model_key(self) -> ForwardSpec:
        """The part of the spec that decides the model and its basis (``restart`` aside)."""
        return ForwardSpec(
            self.case,
            self.element_size,
            self.n_modes,
            self.f_max,
            self.cache_dir,
            self.modes_file,
            True,
            self.petsc_options,
        )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["petsc_options"] = list(self.petsc_options)
        return d

    @classmethod
    def from_dict(cls, d: dict | ForwardSpec) -> ForwardSpec:
        if isinstance(d, ForwardSpec):
            return d
        return cls(**_known(d, cls, "forward spec"))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> ForwardSpec:
        return cls.from_dict(json.loads(text))


PARAMETER_SETS = ("droppers", "all")


@dataclass(frozen=True)
class IdentificationSpec:
    """An identification problem: the forward, the observations and what is identified.

    algorithm : 'A1'..'A5' (the paper's BO schedules).
    spans : (first, last) spans whose parameters are identified; None = the case's sector.
    parameters : GN only: ``droppers`` (the default) or ``all`` (droppers and the three mast
        parameters H_mw, H_sa, Y_sa of the masts of those spans). None = the algorithm's own
        set (A4/A5 droppers; A1-A3 droppers and masts; GN droppers).
    calibrate : GN only: global parameters estimated with the geometry, ``NAME:REL`` each
        (:func:`problem.calibration.parse_calibrate`; checked against the case there).
    """

    forward: ForwardSpec
    observations: tuple[Observation, ...] = field(default_factory=tuple)
    algorithm: str = "A4"
    spans: tuple[int, int] | None = None
    parameters: str | None = None
    calibrate: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "forward", ForwardSpec.from_dict(self.forward))
        obs = tuple(
            o
            if isinstance(o, Observation)
            else Observation(**_known(o, Observation, "observation"))
            for o in self.observations
        )
        object.__setattr__(self, "observations", obs)
        object.__setattr__(self, "algorithm", str(self.algorithm).upper())
        if self.spans is not None:
            a, b = (int(v) for v in self.spans)
            if a > b:
                raise UserError(f"--spans: FIRST must be <= LAST, got {a}:{b}")
            object.__setattr__(self, "spans", (a, b))
        if self.parameters is not None:
            if self.parameters not in PARAMETER_SETS:
                allowed = ", ".join(PARAMETER_SETS)
                raise UserError(f"--parameters: must be one of {allowed}, got {self.parameters!r}")
            if self.algorithm != "GN":
                raise UserError(
                    f"--parameters: only for --algorithm GN (the paper's {self.algorithm} "
                    "identifies its own parameter set)"
                )
        object.__setattr__(self, "calibrate", tuple(str(c) for c in self.calibrate or ()))
        if self.calibrate and self.algorithm != "GN":
            raise UserError(
                f"--calibrate: only for --algorithm GN (not {self.algorithm}): the global "
                "parameters are estimated with the geometry by Gauss-Newton"
            )

    @property
    def records(self) -> tuple[Observation, ...]:
        """The force records."""
        return tuple(o for o in self.observations if o.kind == "force")

    def to_dict(self) -> dict:
        return {
            "forward": self.forward.to_dict(),
            "observations": [asdict(o) for o in self.observations],
            "algorithm": self.algorithm,
            "spans": None if self.spans is None else list(self.spans),
            # only when set: the specs (and run keys) of earlier runs stay as they were
            **({"parameters": self.parameters} if self.parameters is not None else {}),
            **({"calibrate": list(self.calibrate)} if self.calibrate else {}),
        }

    @classmethod
    def from_dict(cls, d: dict | IdentificationSpec) -> IdentificationSpec:
        if isinstance(d, IdentificationSpec):
            return d
        d = _known(d, cls, "identification spec")
        if "forward" not in d:
            raise UserError("identification spec: forward: missing (the forward model spec)")
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> IdentificationSpec:
        return cls.from_dict(json.loads(text))


def _known(d: dict, cls, what: str) -> dict:
    if not isinstance(d, dict):
        raise UserError(f"{what}: must be a table/object, got {type(d).__name__}")
    allowed = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise UserError(
            f"{what}: {unknown[0]}: unknown key (allowed: {', '.join(sorted(allowed))})"
        )
    return dict(d)
