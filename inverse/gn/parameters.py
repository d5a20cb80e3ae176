"""The parameters a Gauss-Newton identification sees: plain arrays, no physics.

The joining layer builds a :class:`GNParameters` from the case's parameter layout (names, bounds,
span and position of each parameter); the inverse layer needs nothing else. The prior is
Gaussian, N(mean, prior_std^2) per parameter, by default N(0, (bound/2)^2) with
``bound = max(|lower|, |upper|)``.

A parameter may act on the whole record (``whole_record``: a global model value, such as a
pantograph mass, calibrated with the geometry): it is free in every window, belongs to no
span, and its finite-difference column is a full run (no restart from an incumbent's state, no
truncation). ``fd_step`` gives a parameter its own finite-difference step (in its units; NaN:
the config's ``fd_step``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from common.errors import UserError

__all__ = ["GNParameters", "pair_mean_and_difference", "twin_pairs", "windows_of"]

_TWIN = re.compile(r"^(?P<stem>.+)\.w(?P<wire>[12])$")


@dataclass(frozen=True)
class GNParameters:
    """Names, bounds (m), span (int), position x (m) and prior of each parameter.

    pairs : index pairs ``(i, j)`` of parameters that may be exchanged (wire 1 / wire 2 of the
        same dropper position): the swap trial of Gauss-Newton tries ``theta[i] <-> theta[j]``.
    prior_mean, prior_std : m; default 0 and ``max(|lower|, |upper|) / 2``.
    whole_record : (n,) bool, default all False: parameters that act on the whole record.
    fd_step : (n,) finite-difference step of each parameter (its units), NaN = the config's.
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    span: np.ndarray
    x: np.ndarray
    pairs: tuple[tuple[int, int], ...] = ()
    prior_mean: np.ndarray | None = field(default=None)
    prior_std: np.ndarray | None = field(default=None)
    whole_record: np.ndarray | None = field(default=None)
    fd_step: np.ndarray | None = field(default=None)

    def __post_init__(self):
        n = len(self.names)
        arrays = {}
        for name in ("lower", "upper", "x"):
            a = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if a.shape != (n,):
                raise ValueError(f"GNParameters: {name} has {a.size} entries, names {n}")
            arrays[name] = a
        span = np.asarray(self.span, dtype=int).reshape(-1)
        if span.shape != (n,):
            raise ValueError(f"GNParameters: span has {span.size} entries, names {n}")
        if np.any(arrays["lower"] >= arrays["upper"]):
            i = int(np.argmax(arrays["lower"] >= arrays["upper"]))
            raise UserError(f"parameters: {self.names[i]}: lower bound must be below the upper")
        bound = np.maximum(np.abs(arrays["lower"]), np.abs(arrays["upper"]))
        mean = np.zeros(n) if self.prior_mean is None else np.asarray(self.prior_mean, float)
        std = 0.5 * bound if self.prior_std is None else np.asarray(self.prior_std, float)
        if mean.shape != (n,) or std.shape != (n,) or np.any(~(std > 0)):
            raise ValueError("GNParameters: prior_mean/prior_std must be (n,) with std > 0")
        whole = (
            np.zeros(n, bool) if self.whole_record is None else np.asarray(self.whole_record, bool)
        )
        step = np.full(n, np.nan) if self.fd_step is None else np.asarray(self.fd_step, float)
        if whole.shape != (n,) or step.shape != (n,) or np.any(step <= 0):
            raise ValueError("GNParameters: whole_record/fd_step must be (n,), fd_step > 0")
        for i, j in self.pairs:
            if not (0 <= i < n and 0 <= j < n and i != j):
                raise ValueError(f"GNParameters: bad pair ({i}, {j}) for {n} parameters")
        extra = (("whole_record", whole), ("fd_step", step))
        for name, a in (*arrays.items(), ("span", span), ("prior_mean", mean), ("prior_std", std),
                        *extra):  # fmt: skip
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "pairs", tuple((int(i), int(j)) for i, j in self.pairs))

    def __len__(self) -> int:
        return len(self.names)

    @classmethod
    def from_layout(cls, layout) -> GNParameters:
        """From any layout with ``parameters`` (each with ``name``, ``lower``, ``upper``, ``x``,
        ``span`` and ``mast``; duck-typed, nothing imported). A mast parameter (span 0) is
        windowed with the span that starts at its mast (span number = mast number)."""
        ps = list(layout.parameters)
        names = tuple(p.name for p in ps)
        return cls(
            names,
            np.array([p.lower for p in ps], dtype=float),
            np.array([p.upper for p in ps], dtype=float),
            np.array([p.span if getattr(p, "span", 0) else p.mast for p in ps], dtype=int),
            np.array([p.x for p in ps], dtype=float),
            twin_pairs(names),
        )

    def indices_of_spans(self, spans) -> np.ndarray:
        """Indices of the parameters whose span is in ``spans`` (sorted), not those that act on
        the whole record."""
        inside = np.isin(self.span, np.asarray(list(spans), dtype=int))
        return np.flatnonzero(inside & ~self.whole_record)

    def window_free(self, spans) -> np.ndarray:
        """The free parameters of a window over ``spans``: those of the spans and every
        parameter that acts on the whole record (sorted)."""
        return np.flatnonzero(
            np.isin(self.span, np.asarray(list(spans), dtype=int)) | self.whole_record
        )

    @property
    def spans(self) -> list[int]:
        """The spans of the parameters that belong to one (sorted)."""
        return sorted(set(self.span[~self.whole_record].tolist()))

    def clip(self, theta: np.ndarray) -> np.ndarray:
        """``theta`` clipped to the bounds (m)."""
        return np.clip(np.asarray(theta, dtype=float), self.lower, self.upper)

    def to_dict(self) -> dict:
        """JSON-safe description (part of a journal key)."""
        return {
            "names": list(self.names),
            "lower": self.lower.tolist(),
            "upper": self.upper.tolist(),
            "span": self.span.tolist(),
            "x": self.x.tolist(),
            "pairs": [list(p) for p in self.pairs],
            "prior_mean": self.prior_mean.tolist(),
            "prior_std": self.prior_std.tolist(),
            # only when used: the journal keys of runs without them stay as they were
            **(
                {"whole_record": self.whole_record.tolist(),
                 "fd_step": [None if np.isnan(h) else h for h in self.fd_step.tolist()]}
                if self.whole_record.any() or np.isfinite(self.fd_step).any() else {}
            ),
        }  # fmt: skip


def twin_pairs(names) -> tuple[tuple[int, int], ...]:
    """Pairs ``(i, j)`` of names that differ only in a trailing ``.w1`` / ``.w2``."""
    by_stem: dict[str, dict[str, int]] = {}
    for i, name in enumerate(names):
        m = _TWIN.match(name)
        if m:
            by_stem.setdefault(m["stem"], {})[m["wire"]] = i
    return tuple((d["1"], d["2"]) for d in by_stem.values() if "1" in d and "2" in d)


def pair_mean_and_difference(values, pairs) -> tuple[np.ndarray, np.ndarray]:
    """The mean (w1 + w2) / 2 and the difference w1 - w2 of ``values`` over the twin ``pairs``
    (index pairs, e.g. :func:`twin_pairs`); units of ``values``."""
    v = np.asarray(values, dtype=float)
    ij = np.asarray(pairs, dtype=int).reshape(-1, 2)
    return 0.5 * (v[ij[:, 0]] + v[ij[:, 1]]), v[ij[:, 0]] - v[ij[:, 1]]


def windows_of(spans, size: int | None, overlap: int = 0) -> list[tuple[int, ...]]:
    """Windows of consecutive spans identified together.

    size : spans per window; None = one window with all spans (``--window all``).
    overlap : spans shared by consecutive windows (0 <= overlap < size).
    """
    spans = sorted({int(s) for s in spans})
    if not spans:
        raise UserError("window: no span to identify")
    if size is None:
        return [tuple(spans)]
    if not (isinstance(size, int) and size >= 1):
        raise UserError(f"config: window.size: must be an integer >= 1 or 'all', got {size!r}")
    if not (isinstance(overlap, int) and 0 <= overlap < size):
        raise UserError(
            f"config: window.overlap: must be an integer in 0..{size - 1}, got {overlap!r}"
        )
    out, start = [], 0
    while True:
        out.append(tuple(spans[start : start + size]))
        if start + size >= len(spans):
            return out
        start += size - overlap
