"""The parameter vocabulary of the identification: named parameters, bounds and groups.

A *parameter vector* ``theta`` (m) holds deviations from the design geometry, one entry per named
parameter of a :class:`ParameterLayout`:

- ``L_d.s08.p3.w1``: unstressed length deviation of the dropper at position 3 (1-based) of
  span 8, on contact wire 1 (or 2); bounds +-0.025 m;
- ``H_mw.m08``: messenger attachment height at mast 8; bounds +-0.05 m;
- ``H_sa.m08``, ``Y_sa.m08``: steady-arm attachment height and lateral position at mast 8;
  bounds +-0.05 m.

Pure numpy: the optimisers group and bound parameters through this module and never see the
model that the values enter (the joining layer, ``problem.parameters``, builds layouts from a
case and maps them onto the finite-element deviations).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.errors import UserError

__all__ = [
    "DROPPER_BOUND",
    "MAST_BOUND",
    "MAST_KINDS",
    "Parameter",
    "ParameterLayout",
    "dropper_name",
    "mast_name",
]

DROPPER_BOUND = 0.025  # m
MAST_BOUND = 0.05  # m
MAST_KINDS = ("H_mw", "H_sa", "Y_sa")


def dropper_name(span: int, position: int, wire: int) -> str:
    """Name of a dropper parameter, e.g. ``L_d.s08.p3.w1``."""
    return f"L_d.s{span:02d}.p{position}.w{wire}"


def mast_name(kind: str, mast: int) -> str:
    """Name of a mast parameter, e.g. ``H_mw.m08``."""
    return f"{kind}.m{mast:02d}"


@dataclass(frozen=True)
class Parameter:
    """One named parameter.

    ``kind`` is ``L_d``, ``H_mw``, ``H_sa`` or ``Y_sa``; ``span``/``position``/``wire`` are set for
    droppers (0 otherwise), ``mast`` for mast parameters (0 otherwise). ``x`` (m) is the dropper
    or mast position along the track; ``lower``/``upper`` the bounds (m).
    """

    name: str
    kind: str
    lower: float
    upper: float
    x: float
    span: int = 0
    position: int = 0
    wire: int = 0
    mast: int = 0

    @property
    def group(self) -> str:
        """Span group (``span08``) for droppers, mast group (``mast08``) otherwise."""
        return f"span{self.span:02d}" if self.kind == "L_d" else f"mast{self.mast:02d}"

    @property
    def pair(self) -> str | None:
        """Dropper-pair group (``pair.s08.p3``: both wires at one position); None for masts."""
        return f"pair.s{self.span:02d}.p{self.position}" if self.kind == "L_d" else None


@dataclass(frozen=True)
class ParameterLayout:
    """An ordered set of named parameters of one catenary section.

    ``mast_x`` is the x of masts 1..n_masts (m; the span windows of the objective);
    ``case_name`` names the section. Nothing here knows how a parameter enters a model: the
    joining layer maps a vector of this layout onto the finite-element deviations.
    """

    parameters: tuple[Parameter, ...]
    mast_x: tuple[float, ...]
    case_name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {p.name: i for i, p in enumerate(self.parameters)})
        if len(self._index) != len(self.parameters):
            raise ValueError("duplicate parameter names in layout")

    # -- basic access ---------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.parameters)

    @property
    def size(self) -> int:
        return len(self.parameters)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def n_masts(self) -> int:
        return len(self.mast_x)

    @property
    def lower(self) -> np.ndarray:
        return np.array([p.lower for p in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        return np.array([p.upper for p in self.parameters])

    @property
    def bounds(self) -> np.ndarray:
        """(n, 2) lower and upper bounds (m)."""
        return np.column_stack([self.lower, self.upper])

    @property
    def x(self) -> np.ndarray:
        """(n,) position along the track of each parameter (m)."""
        return np.array([p.x for p in self.parameters])

    def index(self, name: str) -> int:
        """Position of ``name`` in the layout; KeyError if absent."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> Parameter:
        return self.parameters[self.index(name)]

    def zeros(self) -> np.ndarray:
        return np.zeros(len(self.parameters))

    # -- groups ---------------------------------------------------------------------------
    @property
    def spans(self) -> tuple[int, ...]:
        """Spans with at least one dropper parameter in the layout, increasing."""
        return tuple(sorted({p.span for p in self.parameters if p.kind == "L_d"}))

    @property
    def masts(self) -> tuple[int, ...]:
        """Masts with at least one parameter in the layout, increasing."""
        return tuple(sorted({p.mast for p in self.parameters if p.kind != "L_d"}))

    def span_names(self, span: int) -> list[str]:
        """Dropper parameters of one span, in layout order."""
        return [p.name for p in self.parameters if p.kind == "L_d" and p.span == span]

    def mast_names(self, mast: int) -> list[str]:
        """H_mw, H_sa, Y_sa names of one mast present in the layout."""
        return [p.name for p in self.parameters if p.kind != "L_d" and p.mast == mast]

    def pairs(self, span: int) -> list[list[str]]:
        """Dropper pairs of a span: for each position, the names of its droppers (one per wire)."""
        out: dict[int, list[str]] = {}
        for p in self.parameters:
            if p.kind == "L_d" and p.span == span:
                out.setdefault(p.position, []).append(p.name)
        return [out[k] for k in sorted(out)]

    def groups(self, kind: str = "span") -> dict[str, list[str]]:
        """Groups of names: ``kind`` = 'span' (droppers by span), 'mast', or 'pair'."""
        out: dict[str, list[str]] = {}
        for p in self.parameters:
            if kind == "pair":
                key = p.pair
            elif kind == "span":
                key = p.group if p.kind == "L_d" else None
            elif kind == "mast":
                key = p.group if p.kind != "L_d" else None
            else:
                raise ValueError(f"group kind must be 'span', 'mast' or 'pair', not {kind!r}")
            if key is not None:
                out.setdefault(key, []).append(p.name)
        return out

    # -- subsets and embedding ------------------------------------------------------------
    def subset(self, names) -> ParameterLayout:
        """Layout with only ``names`` (kept in this layout's order)."""
        wanted = set(names)
        for n in wanted:
            self.index(n)
        return ParameterLayout(
            tuple(p for p in self.parameters if p.name in wanted), self.mast_x, self.case_name
        )

    def embed(self, sub: ParameterLayout, theta_sub: np.ndarray, base=None) -> np.ndarray:
        """Vector of this layout with ``sub``'s values put in (others from ``base`` or zero)."""
        theta_sub = np.asarray(theta_sub, dtype=float)
        if theta_sub.shape != (len(sub),):
            raise ValueError(f"theta has shape {theta_sub.shape}, layout needs ({len(sub)},)")
        out = self.zeros() if base is None else np.array(base, dtype=float, copy=True)
        out[[self.index(n) for n in sub.names]] = theta_sub
        return out

    def restrict(self, sub: ParameterLayout, theta: np.ndarray) -> np.ndarray:
        """Values of ``sub``'s parameters taken from a vector of this layout."""
        theta = np.asarray(theta, dtype=float)
        return theta[[self.index(n) for n in sub.names]]

    def check(self, theta: np.ndarray, source: str = "<theta>") -> None:
        """Raise UserError naming ``source``, the parameter and its bounds if out of bounds."""
        theta = np.asarray(theta, dtype=float)
        for p, v in zip(self.parameters, theta, strict=True):
            if not (np.isfinite(v) and p.lower - 1e-12 <= v <= p.upper + 1e-12):
                raise UserError(
                    f"{source}: {p.name}: value {v:.6g} m outside the bounds "
                    f"[{p.lower:g}, {p.upper:g}] m"
                )
