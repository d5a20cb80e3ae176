"""Toy forwards for the Gauss-Newton machinery (test support, not product code).

:class:`CausalToy` behaves like the FE forward where it matters to the optimiser: each parameter
changes the raw force only from its position x on (a decaying oscillation), the force goes
through the caller's filter, a request restarted at ``restart_x`` takes the raw force before it
from the incumbent's run, samples at or after ``stop_x`` are NaN, and static-only requests return
only the survey values. :class:`LinearToy` is exactly linear (closed-form posterior).
:class:`SwapToy` has a twin pair whose exchange is a local minimum.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from common.lowpass import lowpass
from inverse.evaluator import EvalRequest, ForwardResult
from inverse.gn.config import GNConfig
from inverse.gn.parameters import GNParameters, twin_pairs

# the optimiser's settings for the toys, over GNConfig's (the FE model's) defaults: the toys are
# smooth and small, so a plain descent with a tight stopping test, columns restarted 5 m before
# each parameter, no continuation, multistart, polish or measured curvature
TOY_GN = {
    "max_iterations": 30,
    "chi2_tol": 1e-3,
    "cutoffs": (),
    "column_margin": 5.0,
    "restart_per": "parameter",
    "max_swap_rounds": 3,
    "multistart_starts": 0,
    "multistart_chi2": 3.0,
    "multistart_iterations": 4,
    "polish_directions": 0,
    "polish_rounds": 2,
    "curvature_directions": 0,
    "hessian_max_variables": 0,
}


def toy_config(**kw) -> GNConfig:
    """A :class:`GNConfig` for the toys: :data:`TOY_GN` with ``kw`` over it."""
    return GNConfig(**{**TOY_GN, **kw})


SPEED = 192.0 / 3.6  # m/s
DT = 2e-3  # s


butter_lowpass = lowpass  # the project's filter: 4th-order Butterworth, forward-backward


def dropper_parameters(
    n_spans: int = 2,
    positions: int = 4,
    span_length: float = 50.0,
    x0: float = 20.0,
    bound: float = 0.025,
) -> GNParameters:
    """Twin-wire dropper parameters ``L_d.sSS.pP.wW`` evenly spaced in ``n_spans`` spans."""
    names, span, x = [], [], []
    for s in range(1, n_spans + 1):
        for p in range(1, positions + 1):
            xp = x0 + (s - 1) * span_length + p * span_length / (positions + 1)
            for w in (1, 2):
                names.append(f"L_d.s{s:02d}.p{p}.w{w}")
                span.append(s)
                x.append(xp)
    n = len(names)
    return GNParameters(
        tuple(names),
        np.full(n, -bound),
        np.full(n, bound),
        np.array(span),
        np.array(x),
        twin_pairs(names),
    )


def central_difference_jacobian(toy, obs, theta: np.ndarray, h: float = 2e-4) -> np.ndarray:
    """(n_data, n) whitened central differences (step ``h`` m) of the force record ``obs``
    from full runs of ``toy``: the reference restarted and truncated columns are checked on."""
    cols = []
    for i in range(theta.size):
        d = np.zeros(theta.size)
        d[i] = h
        fp = obs.predict(toy(EvalRequest(theta + d)), np.zeros(0))
        fm = obs.predict(toy(EvalRequest(theta - d)), np.zeros(0))
        cols.append((fp - fm) / (2 * h))
    return obs.blocks[0].whiten(np.column_stack(cols))


def model_grid(length: float, speed: float = SPEED, dt: float = DT) -> np.ndarray:
    """Sample positions (m) of a run over ``length`` m at ``speed`` m/s every ``dt`` s."""
    return np.arange(0.0, length, speed * dt)


class CausalToy:
    """Analytic causal forward on ``x`` (m) for ``params``; see the module docstring.

    amplitude : N of a parameter's response at its bound; decay : m; nonlinear : coefficient
    of ``u^2`` in the response ``u + nonlinear u^2`` (``u`` = theta / bound).
    survey_points : (x, wire, quantity) list; the static value there is a smooth kernel sum.
    fail_after : raise after this many calls (resume tests).
    """

    def __init__(
        self,
        params: GNParameters,
        x: np.ndarray,
        filt=butter_lowpass,
        amplitude: float = 10.0,
        decay: float = 6.0,
        nonlinear: float = 0.3,
        survey_points=None,
        contact_height: bool = False,
        fail_after: int | None = None,
        dt: float = DT,
    ):
        self.params = params
        self.x = np.asarray(x, dtype=float)
        self.filt = filt
        self.dt = dt
        self.nonlinear = nonlinear
        self.survey_points = list(survey_points or [])
        self.contact_height = contact_height
        self.fail_after = fail_after
        self.calls = 0
        self.requests: list[EvalRequest] = []
        wire = np.array([2 if n.endswith(".w2") else 1 for n in params.names])
        self.wire = wire
        xs = self.x[None, :] - params.x[:, None]
        on = xs >= 0
        xi = np.where(on, xs, 0.0)
        wavelength = np.where(wire == 1, 7.0, 4.5)
        phase = np.where(wire == 1, 0.5 * np.pi, 0.0)
        self._shape = np.where(
            on,
            amplitude
            * np.exp(-xi / decay)
            * np.sin(2 * np.pi * xi / wavelength[:, None] + phase[:, None]),
            0.0,
        )
        self._height = -np.exp(-((xs / 3.0) ** 2))  # m per m of parameter
        self._base = 140.0 + 15.0 * np.sin(2 * np.pi * self.x / 55.0) + 5.0 * np.sin(self.x / 3.0)
        self._bound = np.maximum(np.abs(params.lower), np.abs(params.upper))

    def raw_force(self, theta) -> np.ndarray:
        u = np.asarray(theta, dtype=float) / self._bound
        return self._base + (u + self.nonlinear * u * u) @ self._shape

    def force(self, theta) -> np.ndarray:
        raw = self.raw_force(theta)
        return raw if self.filt is None else self.filt(raw, self.dt)

    def height(self, theta) -> np.ndarray:
        return 5.3 + np.asarray(theta, dtype=float) @ self._height

    def survey(self, theta) -> np.ndarray:
        th = np.asarray(theta, dtype=float)
        out = []
        for x, wire, quantity in self.survey_points:
            k = np.exp(-(((x - self.params.x) / 4.0) ** 2))
            w = {"contact1": self.wire == 1, "contact2": self.wire == 2}.get(wire, True)
            k = k * np.where(w, 1.0, 0.3) * (1.0 if quantity == "height" else 0.2)
            out.append(5.3 - k @ th)
        return np.array(out)

    def __call__(self, req: EvalRequest) -> ForwardResult:
        if self.fail_after is not None and self.calls >= self.fail_after:
            raise RuntimeError(f"toy: simulated crash after {self.calls} calls")
        self.calls += 1
        self.requests.append(req)
        t0 = time.perf_counter()
        obs = {}
        if self.survey_points:
            obs["survey"] = self.survey(req.theta)
        if req.static_only:
            return ForwardResult(np.zeros(0), time.perf_counter() - t0 + 1e-9, {}, obs)
        raw = self.raw_force(req.theta)
        h = self.height(req.theta)
        if req.restart_x is not None and req.incumbent is not None:
            before = self.x < req.restart_x
            raw[before] = self.raw_force(req.incumbent)[before]
            h[before] = self.height(req.incumbent)[before]
        f = raw if self.filt is None else self.filt(raw, self.dt)
        if req.stop_x is not None:
            after = self.x >= req.stop_x
            f[after] = np.nan
            h[after] = np.nan
        if self.contact_height:
            obs["contact_height"] = h
        info = {"restart_x": req.restart_x}
        return ForwardResult(f, time.perf_counter() - t0 + 1e-9, info, obs)


class LinearToy:
    """``force = base + G theta`` on ``x`` (no filter), ``survey = s0 + S theta``; exact linear."""

    def __init__(self, params: GNParameters, x: np.ndarray, n_survey: int = 0, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.x = np.asarray(x, dtype=float)
        xs = self.x[None, :] - params.x[:, None]
        self.G = (
            400.0 * np.exp(-np.abs(xs) / 5.0) * np.cos(xs * rng.uniform(0.5, 1.5, (len(params), 1)))
        ).T
        self.base = 150.0 + 10.0 * np.sin(self.x / 8.0)
        self.S = rng.normal(size=(n_survey, len(params)))
        self.s0 = 5.0 + rng.normal(size=n_survey) * 0.01
        self.calls = 0

    def __call__(self, req: EvalRequest) -> ForwardResult:
        self.calls += 1
        th = np.asarray(req.theta, dtype=float)
        obs = {"survey": self.s0 + self.S @ th} if self.S.shape[0] else {}
        f = np.zeros(0) if req.static_only else self.base + self.G @ th
        return ForwardResult(f, 1e-9, {}, obs)


@dataclass
class SwapToy:
    """One twin pair at x = 20 m whose force sees (w1 + w2), (w1 - w2)^2 and weakly (w1 - w2).

    From the exchanged truth, the descent stops in a local minimum; the swap trial leaves it.
    """

    x: np.ndarray
    bound: float = 0.025
    calls: int = 0

    def force(self, theta) -> np.ndarray:
        u = np.asarray(theta, dtype=float) / self.bound
        xs = np.clip(self.x - 20.0, 0.0, None)
        env = np.exp(-xs / 8.0) * (self.x >= 20.0)
        s_sum = 10.0 * env * np.sin(2 * np.pi * xs / 7.0)
        s_dd = 10.0 * env * np.sin(2 * np.pi * xs / 4.0)
        s_d = 1.0 * env * np.cos(2 * np.pi * xs / 5.5)
        d = u[0] - u[1]
        return 140.0 + (u[0] + u[1]) * s_sum + d * d * s_dd + d * s_d

    def __call__(self, req: EvalRequest) -> ForwardResult:
        self.calls += 1
        return ForwardResult(self.force(req.theta), 1e-9, {})


def pair_parameters(bound: float = 0.025) -> GNParameters:
    names = ("L_d.s01.p1.w1", "L_d.s01.p1.w2")
    return GNParameters(
        names,
        np.full(2, -bound),
        np.full(2, bound),
        np.array([1, 1]),
        np.array([20.0, 20.0]),
        twin_pairs(names),
    )


def survey_points_every(dx: float, x0: float, x1: float):
    """Height survey points of both contact wires every ``dx`` m in [x0, x1)."""
    return [
        (float(x), w, "height") for x in np.arange(x0, x1, dx) for w in ("contact1", "contact2")
    ]


def causal_toy_forward(n_spans: int = 1, length: float = 110.0, survey_dx: float | None = 10.0):
    """Forward factory for MPI tests (target ``tests.support.gn_toys:causal_toy_forward``): a
    filtered :class:`CausalToy` with a contact-height trace and a survey every ``survey_dx`` m."""
    par = dropper_parameters(n_spans=n_spans)
    pts = survey_points_every(survey_dx, 22.0, length - 10.0) if survey_dx else None
    return CausalToy(par, model_grid(length), survey_points=pts, contact_height=True)
