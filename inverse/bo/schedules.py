"""The paper's identification algorithms A1..A5 (Tables 4 and 5) as data-driven schedules.

A schedule is a tree of :class:`Step` (one BO subproblem: up to 5 variables and an error window)
and :class:`Repeat` (a loop that runs its body again while the error in its ``until`` window is
above the tolerance and still decreasing, at most ``max_passes`` times).

- A1: repeat (global) { mast m (H_mw, H_sa, Y_sa) for m = first..last;
  then for spans first..last, for pair p: the pair's two L_d }.
- A2: repeat (global) { for span s: mast s, then the pairs of span s }.
- A3: for span s: repeat (global) { mast s, the pairs of span s, mast s+1 }.
- A4: for span s: repeat (global) { the pairs of span s } (dropper lengths only; global error).
- A5: for span s: repeat (span s) { the pairs of span s, objective = span-s error }.

Spans and masts are those of the layout (``identified_spans`` of the case). The paper's Table 5
writes spans 8..17 for A4/A5 while its parameters cover spans 8..18; here A4/A5 run over all
spans of the layout (8..18 for CA-220). Masts that are not in the layout (e.g. mast s+1 = 19 in
A3) are skipped.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from common.errors import UserError
from inverse.layout import ParameterLayout

__all__ = [
    "ALGORITHMS",
    "Repeat",
    "Schedule",
    "ScheduleConfig",
    "Step",
    "build_schedule",
]

ALGORITHMS = ("A1", "A2", "A3", "A4", "A5")


@dataclass(frozen=True)
class Step:
    """One BO subproblem: variables, error window ('global' or 'span s') and a label."""

    names: tuple[str, ...]
    window: str
    label: str


@dataclass(frozen=True)
class Repeat:
    """Run ``body`` again while the error in window ``until`` is > tolerance and decreasing."""

    body: tuple[Step | Repeat, ...]
    until: str
    max_passes: int
    label: str


@dataclass(frozen=True)
class ScheduleConfig:
    """Loop and stopping settings.

    tolerance : stop when the loop's error (N) is at or below this.
    min_rel_decrease : a pass 'decreases' the error if it lowers it by at least this fraction.
    max_outer : passes of the outer loop of A1/A2; max_inner : passes per span of A3/A4/A5.
    """

    tolerance: float = 0.0
    min_rel_decrease: float = 0.01
    max_outer: int = 3
    max_inner: int = 4

    def __post_init__(self) -> None:
        if not (self.tolerance >= 0.0):
            raise UserError(f"config: schedule.tolerance: must be >= 0 N, got {self.tolerance!r}")
        if not (0.0 <= self.min_rel_decrease < 1.0):
            raise UserError(
                "config: schedule.min_rel_decrease: must be in [0, 1), "
                f"got {self.min_rel_decrease!r}"
            )
        for name in ("max_outer", "max_inner"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise UserError(f"config: schedule.{name}: must be an integer >= 1, got {v!r}")

    @classmethod
    def from_dict(cls, d: dict) -> ScheduleConfig:
        known = {f.name for f in fields(cls)}
        for k in d:
            if k not in known:
                raise UserError(f"config: schedule.{k}: unknown key (allowed: {sorted(known)})")
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Schedule:
    """An algorithm as a tree of steps and loops."""

    algorithm: str
    body: tuple[Step | Repeat, ...]

    def steps(self) -> list[Step]:
        """The steps of one pass through every loop, in order."""
        out: list[Step] = []

        def walk(nodes):
            for n in nodes:
                if isinstance(n, Step):
                    out.append(n)
                else:
                    walk(n.body)

        walk(self.body)
        return out


def _mast_step(layout: ParameterLayout, m: int, window: str = "global") -> list[Step]:
    names = tuple(layout.mast_names(m))
    return [Step(names, window, f"mast {m}")] if names else []


def _pair_steps(layout: ParameterLayout, s: int, window: str = "global") -> list[Step]:
    steps = []
    for pair in layout.pairs(s):
        p = layout[pair[0]].position
        steps.append(Step(tuple(pair), window, f"span {s} pair {p}"))
    return steps


def build_schedule(
    layout: ParameterLayout, algorithm: str, config: ScheduleConfig | None = None
) -> Schedule:
    """The schedule of ``algorithm`` ('A1'..'A5') over the spans and masts of ``layout``."""
    cfg = config or ScheduleConfig()
    alg = str(algorithm).upper()
    if alg not in ALGORITHMS:
        raise UserError(f"algorithm: unknown {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
    spans, masts = layout.spans, layout.masts
    if alg in ("A4", "A5") and not spans:
        raise UserError("algorithm: A4/A5 need dropper parameters in the layout")
    body: list[Step | Repeat] = []
    if alg == "A1":
        inner: list[Step] = []
        for m in masts:
            inner += _mast_step(layout, m)
        for s in spans:
            inner += _pair_steps(layout, s)
        body = [Repeat(tuple(inner), "global", cfg.max_outer, "outer")]
    elif alg == "A2":
        inner = []
        for s in spans:
            inner += _mast_step(layout, s) + _pair_steps(layout, s)
        body = [Repeat(tuple(inner), "global", cfg.max_outer, "outer")]
    elif alg == "A3":
        for s in sorted(set(spans) | set(masts)):
            inner = _mast_step(layout, s) + _pair_steps(layout, s) + _mast_step(layout, s + 1)
            if inner:
                body.append(Repeat(tuple(inner), "global", cfg.max_inner, f"span {s}"))
    elif alg == "A4":
        for s in spans:
            body.append(Repeat(tuple(_pair_steps(layout, s)), "global", cfg.max_inner, f"span {s}"))
    else:  # A5
        for s in spans:
            w = f"span {s}"
            body.append(Repeat(tuple(_pair_steps(layout, s, w)), w, cfg.max_inner, w))
    return Schedule(alg, tuple(body))
