"""One Bayesian-optimisation subproblem (scikit-optimize ask/tell), warm-started at the incumbent.

The incumbent point and its known error are told first; candidates are then asked in batches of
``batch_size`` (``ask(n_points=k)``, constant liar) and evaluated by a batch function (which runs
the simulations, e.g. through an Evaluator). The subproblem's best point replaces the incumbent
only if it lowers the error. Time spent in ask/tell (GP fits) is measured apart from the time
spent in the batch function (simulations).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from common.errors import UserError

__all__ = [
    "BOConfig",
    "SubproblemResult",
    "optimise_subproblem",
    "trust_box",
    "next_trust_radius",
    "MAX_VARIABLES",
]

MAX_VARIABLES = 5
ACQ_FUNCS = ("gp_hedge", "EI", "LCB", "PI")

BatchFunction = Callable[[Sequence[np.ndarray]], list[float]]


@dataclass(frozen=True)
class BOConfig:
    """Settings of one BO subproblem.

    n_calls : new simulations per subproblem (the incumbent is told, not simulated).
    batch_size : candidates asked and simulated together (``ask(n_points=batch_size)``).
    acq_func : 'gp_hedge' (paper-like default), 'EI', 'LCB' or 'PI'.
    acq_optimizer : 'auto', 'lbfgs' or 'sampling'; n_points: acquisition samples.
    n_initial_points : random points before the GP is used (the incumbent counts as one).
    gp_restarts : restarts of the GP hyper-parameter fit (cost of each ask/tell).
    gp_noise : 'gaussian' (noise level fitted) or a fixed noise variance of the normalised error
        (e.g. 1e-8 for a deterministic, smooth forward).
    xi : N, improvement margin of EI/PI (scikit-optimize's absolute ``xi``); make it small against
        the error level you want to reach. kappa : exploration weight of LCB.
    transform : what the GP models: 'rms' (ErrorFc itself, as the paper) or 'mse' (ErrorFc^2,
        the same minimiser; a smooth bowl instead of a cone at an exact match).
    trust_shrink, trust_expand, trust_min : an optional trust region for repeated
        subproblems. The first time a set of variables is optimised, the search box is the
        layout's bounds (the paper). The next time (a later pass of a loop) it is the
        incumbent +- r, inside the bounds, with ``r = max(trust_shrink * r_prev,
        trust_expand * |last accepted move|, trust_min)`` (m, per variable): it shrinks while
        the optimum stays put and widens again when it moves. trust_shrink = 1 (default)
        keeps the full bounds every time.
    """

    n_calls: int = 50
    batch_size: int = 4
    acq_func: str = "gp_hedge"
    acq_optimizer: str = "auto"
    n_initial_points: int = 10
    n_points: int = 1000
    gp_restarts: int = 2
    gp_noise: str | float = "gaussian"
    xi: float = 0.01
    kappa: float = 1.96
    transform: str = "rms"
    trust_shrink: float = 1.0
    trust_expand: float = 3.0
    trust_min: float = 2e-4

    def __post_init__(self) -> None:
        if not (isinstance(self.trust_shrink, int | float) and 0.0 < self.trust_shrink <= 1.0):
            raise UserError(
                f"config: bo.trust_shrink: must be in (0, 1], got {self.trust_shrink!r}"
            )
        if not (isinstance(self.trust_expand, int | float) and self.trust_expand >= 0.0):
            raise UserError(f"config: bo.trust_expand: must be >= 0, got {self.trust_expand!r}")
        if not (isinstance(self.trust_min, int | float) and self.trust_min > 0.0):
            raise UserError(f"config: bo.trust_min: must be > 0 m, got {self.trust_min!r}")
        for name in ("n_calls", "batch_size", "n_initial_points", "n_points"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise UserError(f"config: bo.{name}: must be an integer >= 1, got {v!r}")
        if not isinstance(self.gp_restarts, int) or self.gp_restarts < 0:
            raise UserError(
                f"config: bo.gp_restarts: must be an integer >= 0, got {self.gp_restarts!r}"
            )
        if self.gp_noise != "gaussian" and not (
            isinstance(self.gp_noise, int | float) and self.gp_noise >= 0
        ):
            raise UserError(
                f"config: bo.gp_noise: must be 'gaussian' or a number >= 0, got {self.gp_noise!r}"
            )
        if self.transform not in ("rms", "mse"):
            raise UserError(f"config: bo.transform: must be 'rms' or 'mse', got {self.transform!r}")
        if self.acq_func not in ACQ_FUNCS:
            raise UserError(
                f"config: bo.acq_func: must be one of {ACQ_FUNCS}, got {self.acq_func!r}"
            )
        if self.acq_optimizer not in ("auto", "lbfgs", "sampling"):
            raise UserError(
                "config: bo.acq_optimizer: must be 'auto', 'lbfgs' or 'sampling', "
                f"got {self.acq_optimizer!r}"
            )

    @classmethod
    def from_dict(cls, d: dict) -> BOConfig:
        known = {f.name for f in fields(cls)}
        for k in d:
            if k not in known:
                raise UserError(f"config: bo.{k}: unknown key (allowed: {sorted(known)})")
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class SubproblemResult:
    """Outcome of one subproblem.

    ``values`` (n_sim, k) and ``errors`` (n_sim,) are the simulated candidates in order;
    ``best_values`` the best point (the incumbent if nothing improved); errors in N, times in s.
    """

    names: tuple[str, ...]
    incumbent_values: np.ndarray
    incumbent_error: float
    best_values: np.ndarray
    best_error: float
    best_index: int  # index into values of the best candidate, -1 if the incumbent stayed
    improved: bool
    values: np.ndarray
    errors: np.ndarray
    n_simulations: int
    time_ask_tell: float
    time_simulation: float
    extra: dict = field(default_factory=dict)


def trust_box(bounds: np.ndarray, center: np.ndarray, radius: np.ndarray | None) -> np.ndarray:
    """Search box (k, 2): ``center +- radius`` clipped to ``bounds`` (m); None: ``bounds``."""
    bounds = np.asarray(bounds, dtype=float).reshape(-1, 2)
    if radius is None:
        return bounds
    c = np.clip(np.asarray(center, dtype=float), bounds[:, 0], bounds[:, 1])
    lo = np.maximum(bounds[:, 0], c - radius)
    hi = np.minimum(bounds[:, 1], c + radius)
    return np.stack([lo, hi], axis=1)


def next_trust_radius(box: np.ndarray, move: np.ndarray, config: BOConfig) -> np.ndarray | None:
    """Radius (m) of the next optimisation of the same variables, after one searched ``box``
    that moved the incumbent by ``move`` (0 if it was kept); None: no trust region."""
    if config.trust_shrink >= 1.0:
        return None
    r_prev = 0.5 * (box[:, 1] - box[:, 0])
    step = config.trust_expand * np.max(np.abs(move))
    return np.maximum(np.maximum(config.trust_shrink * r_prev, step), config.trust_min)


def _make_optimizer(bounds: np.ndarray, config: BOConfig, seed: int):
    from skopt import Optimizer
    from skopt.learning import GaussianProcessRegressor
    from skopt.learning.gaussian_process.kernels import ConstantKernel, Matern

    k = bounds.shape[0]
    kernel = ConstantKernel(1.0, (0.01, 1000.0)) * Matern(
        length_scale=np.ones(k), length_scale_bounds=(0.01, 100.0), nu=2.5
    )
    gp = GaussianProcessRegressor(
        kernel=kernel,
        normalize_y=True,
        noise=config.gp_noise,
        n_restarts_optimizer=config.gp_restarts,
        random_state=seed,
    )
    kw = {"n_points": config.n_points}
    if config.acq_optimizer != "sampling":
        kw["n_restarts_optimizer"] = 2
    return Optimizer(
        [(float(lo), float(hi)) for lo, hi in bounds],
        base_estimator=gp,
        acq_func=config.acq_func,
        acq_optimizer=config.acq_optimizer,
        n_initial_points=config.n_initial_points,
        acq_optimizer_kwargs=kw,
        acq_func_kwargs={"xi": config.xi, "kappa": config.kappa},
        random_state=seed,
    )


def optimise_subproblem(
    names: Sequence[str],
    bounds: np.ndarray,
    incumbent_values: np.ndarray,
    incumbent_error: float,
    evaluate_batch: BatchFunction,
    config: BOConfig,
    seed: int,
) -> SubproblemResult:
    """Minimise the error over a few variables with BO, starting from the incumbent.

    Parameters
    ----------
    names : the subproblem's variables (at most 5).
    bounds : (k, 2) lower/upper bounds (m).
    incumbent_values : (k,) current values (m); told first with ``incumbent_error``.
    incumbent_error : ErrorFc of the incumbent in this subproblem's window (N).
    evaluate_batch : maps a list of (k,) candidate values to their errors (N); runs simulations.
    config : BO settings; seed: random_state of the optimiser and of the GP.
    """
    names = tuple(names)
    bounds = np.asarray(bounds, dtype=float).reshape(-1, 2)
    k = len(names)
    if not 1 <= k <= MAX_VARIABLES:
        raise ValueError(f"a subproblem has 1..{MAX_VARIABLES} variables, got {k}")
    inc = np.clip(np.asarray(incumbent_values, dtype=float), bounds[:, 0], bounds[:, 1])
    t_at = 0.0
    t_sim = 0.0
    from threadpoolctl import threadpool_limits

    # GP matrices are tiny: BLAS threads only contend (10x slower on a loaded 2-core machine).
    with warnings.catch_warnings(), threadpool_limits(limits=1):
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        opt = _make_optimizer(bounds, config, seed)

        def tr(e: float) -> float:
            return e * e if config.transform == "mse" else e

        if np.isfinite(incumbent_error):
            opt.tell([float(v) for v in inc], tr(float(incumbent_error)))
        t_at += time.perf_counter() - t0
        vals: list[np.ndarray] = []
        errs: list[float] = []
        while len(vals) < config.n_calls:
            n = min(config.batch_size, config.n_calls - len(vals))
            t0 = time.perf_counter()
            asked = opt.ask(n_points=n) if n > 1 else [opt.ask()]
            t_at += time.perf_counter() - t0
            cand = [np.array(a, dtype=float) for a in asked]
            t0 = time.perf_counter()
            e = [float(v) for v in evaluate_batch(cand)]
            t_sim += time.perf_counter() - t0
            if len(e) != len(cand):
                raise RuntimeError("evaluate_batch returned a wrong number of errors")
            finite = [v for v in errs + e if np.isfinite(v)] + (
                [incumbent_error] if np.isfinite(incumbent_error) else []
            )
            penalty = 10.0 * max(finite) if finite else 1e6
            told = [tr(v) if np.isfinite(v) else tr(penalty) for v in e]
            t0 = time.perf_counter()
            opt.tell([list(map(float, c)) for c in cand], told)
            t_at += time.perf_counter() - t0
            vals += cand
            errs += e
    errors = np.array(errs)
    values = np.array(vals).reshape(-1, k)
    j = int(np.argmin(np.where(np.isfinite(errors), errors, np.inf))) if errs else -1
    improved = j >= 0 and errors[j] < incumbent_error
    return SubproblemResult(
        names=names,
        incumbent_values=inc,
        incumbent_error=float(incumbent_error),
        best_values=values[j].copy() if improved else inc.copy(),
        best_error=float(errors[j]) if improved else float(incumbent_error),
        best_index=j if improved else -1,
        improved=bool(improved),
        values=values,
        errors=errors,
        n_simulations=len(errs),
        time_ask_tell=t_at,
        time_simulation=t_sim,
    )
