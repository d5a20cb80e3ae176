"""A force record (and its optional contact-height trace) as an observation with nuisances.

The prediction reads the simulated force (``ForwardResult.force``, or ``observables[key]``) on
the forward's grid ``model_x`` and samples it at the record's data points through the record's
alignment (:mod:`inverse.nuisance`): offset (N), shift (m), stretch (1). A contact-height trace
(m, the contact-wire height under the pantograph as a measuring pantograph records it) shares
the record's shift and stretch (same odometry), has no offset, and must come with its std.
"""

from __future__ import annotations

import numpy as np

from common.errors import UserError
from inverse.evaluator import ForwardResult
from inverse.force_residual import Filter, filter_noise, force_block, nyquist_step
from inverse.nuisance import alignment_jacobian, sample_aligned
from inverse.residuals import Nuisance, ResidualBlock

__all__ = ["NUISANCE_DEFAULTS", "RecordObservation"]

# kind -> (units, prior std, bound): broad priors, bounds that keep the data on the model grid
NUISANCE_DEFAULTS = {
    "offset": ("N", 20.0, 200.0),
    "shift": ("m", 1.0, 3.0),
    "stretch": ("1", 0.005, 0.02),
}


class RecordObservation:
    """A filtered force record, residual at the filter's Nyquist spacing, with nuisances.

    Parameters
    ----------
    name : label (the record's file name).
    model_x : (m,) m, the forward's sample grid (``ForwardResult.force`` lives on it).
    x, force : (n,) record positions (m, uniform in time) and filtered force (N).
    sector : (x0, x1) m, record positions used. speed : m/s. dt : s between record samples.
    raw_std : N, std of the raw noise (before the filter).
    filt : the filter the record went through, ``filt(signal, dt)``; None = unfiltered.
    cutoff_hz : Hz, sets the data spacing ``1 / (2 cutoff)`` (s).
    whiten : full noise covariance (True) or marginal std only (False).
    contact_height : (n,) m on ``x``, optional; contact_height_std : m (scalar or (n,)),
        required with it.
    estimate : nuisances estimated (subset of offset, shift, stretch); the others stay 0.
    key : observable holding the simulated force (``"force"`` = ``ForwardResult.force``).
    height_key : observable holding the simulated contact height (a record at another speed
        than the forward's first: its own run's).
    band : optional further low-pass ``band(signal, dt)`` with cutoff ``cutoff_hz`` (below the
        record's filter), applied to the record's and the simulated force alike (frequency
        continuation, :meth:`low_passed`); data points then follow ``cutoff_hz``. None = none.
    noise_dt : s between the raw record's samples, where its noise is white (``filt`` is
        applied at that spacing to measure the noise covariance); None = ``dt``.
    simulated_filter : a further filter ``f(signal, dt)`` the simulated force goes through
        before the comparison (a record filtered by another filter than the model's); the
        record's ``filt`` must then include it. None = none.
    """

    dynamic = True

    def __init__(
        self,
        name: str,
        model_x: np.ndarray,
        x: np.ndarray,
        force: np.ndarray,
        sector: tuple[float, float],
        speed: float,
        dt: float,
        raw_std: float,
        filt: Filter | None = None,
        cutoff_hz: float = 20.0,
        whiten: bool = True,
        contact_height: np.ndarray | None = None,
        contact_height_std: float | np.ndarray | None = None,
        estimate: tuple[str, ...] = ("offset", "shift", "stretch"),
        key: str = "force",
        height_key: str = "contact_height",
        band: Filter | None = None,
        noise_dt: float | None = None,
        simulated_filter: Filter | None = None,
    ):
        self._args = dict(
            name=name, model_x=model_x, x=x, force=force, sector=sector, speed=speed, dt=dt,
            raw_std=raw_std, filt=filt, cutoff_hz=cutoff_hz, whiten=whiten,
            contact_height=contact_height, contact_height_std=contact_height_std,
            estimate=estimate, key=key, height_key=height_key, noise_dt=noise_dt,
            simulated_filter=simulated_filter,
        )  # fmt: skip
        self.band = band
        self.simulated_filter = simulated_filter
        self.dt = float(dt)
        noise_dt = self.dt if noise_dt is None else float(noise_dt)
        if band is not None:
            force = band(np.asarray(force, dtype=float), dt)
            if filt is not None:
                first = filt
                filt = lambda s, h: band(first(s, h), h)  # noqa: E731
            else:
                filt = band
            if contact_height is not None:
                raise UserError(f"{name}: a band-limited record has no contact-height block")
        self.name = name
        self.model_x = np.asarray(model_x, dtype=float)
        self.key = key
        self.height_key = height_key
        self.anchor = 0.5 * (float(sector[0]) + float(sector[1]))
        self.step = nyquist_step(speed, dt, cutoff_hz)
        noise = filter_noise(filt, noise_dt) if filt is not None else None
        fb = force_block(f"force:{name}", x, force, sector, dt, raw_std, self.step, noise, whiten)
        lo, hi = self.model_x[0], self.model_x[-1]
        if fb.x[0] < lo or fb.x[-1] > hi:
            raise UserError(
                f"{name}: sector [{sector[0]:g}, {sector[1]:g}] m: outside the simulated "
                f"x range [{lo:g}, {hi:g}] m"
            )
        blocks: list[ResidualBlock] = [fb]
        if contact_height is not None:
            if contact_height_std is None:
                raise UserError(f"{name}: contact_height: needs its std (contact_height_std, m)")
            ch = np.asarray(contact_height, dtype=float)
            if ch.shape != np.asarray(x).shape:
                raise UserError(f"{name}: contact_height: must be on the record's x")
            sel = np.searchsorted(np.asarray(x, dtype=float), fb.x)
            std = np.broadcast_to(np.asarray(contact_height_std, dtype=float), ch.shape)[sel]
            if np.any(~(std > 0)):
                raise UserError(f"{name}: contact_height_std: must be > 0 m")
            if not np.all(np.isfinite(ch[sel])):
                raise UserError(f"{name}: contact_height: NaN inside the sector")
            blocks.append(ResidualBlock(f"contact_height:{name}", "m", fb.x, ch[sel], std.copy()))
        self.blocks = tuple(blocks)
        bad = set(estimate) - set(NUISANCE_DEFAULTS)
        if bad:
            raise UserError(
                f"{name}: nuisances: unknown {sorted(bad)} (allowed offset, shift, stretch)"
            )
        self.kinds = tuple(k for k in NUISANCE_DEFAULTS if k in estimate)
        self.nuisances = tuple(
            Nuisance(
                f"{k}:{name}",
                NUISANCE_DEFAULTS[k][0],
                NUISANCE_DEFAULTS[k][1],
                -NUISANCE_DEFAULTS[k][2],
                NUISANCE_DEFAULTS[k][2],
            )
            for k in self.kinds
        )

    def _alignment(self, nuisance: np.ndarray) -> dict[str, float]:
        a = {"offset": 0.0, "shift": 0.0, "stretch": 0.0}
        a.update({k: float(v) for k, v in zip(self.kinds, nuisance, strict=True)})
        return a

    def low_passed(self, cutoff_hz: float, band: Filter) -> RecordObservation:
        """This record seen through the further low-pass ``band`` (cutoff ``cutoff_hz``, Hz):
        record and simulation filtered alike, data points and noise for that cutoff."""
        return RecordObservation(**{**self._args, "cutoff_hz": float(cutoff_hz)}, band=band)

    def _signal(self, result: ForwardResult, key: str) -> np.ndarray:
        s = result.force if key == "force" else result.observables.get(key)
        if s is None:
            raise ValueError(f"{self.name}: the forward returned no observable {key!r}")
        s = np.asarray(s, dtype=float)
        if self.simulated_filter is not None and key == self.key:
            s = self.simulated_filter(s, self.dt)
        if self.band is not None and key == self.key:
            s = self.band(s, self.dt)
        return s

    def predict(self, result: ForwardResult, nuisance: np.ndarray) -> np.ndarray:
        a = self._alignment(nuisance)
        xd = self.blocks[0].x
        out = [
            sample_aligned(
                self.model_x,
                self._signal(result, self.key),
                xd,
                a["shift"],
                a["stretch"],
                self.anchor,
            )
            + a["offset"]
        ]
        if len(self.blocks) > 1:
            out.append(
                sample_aligned(
                    self.model_x,
                    self._signal(result, self.height_key),
                    xd,
                    a["shift"],
                    a["stretch"],
                    self.anchor,
                )
            )
        return np.concatenate(out)

    def nuisance_jacobian(self, result: ForwardResult, nuisance: np.ndarray) -> np.ndarray:
        a = self._alignment(nuisance)
        xd = self.blocks[0].x
        keys = [self.key] + ([self.height_key] if len(self.blocks) > 1 else [])
        rows = []
        for b, key in enumerate(keys):
            dshift, dstretch = alignment_jacobian(
                self.model_x, self._signal(result, key), xd, a["shift"], a["stretch"], self.anchor
            )
            cols = {
                "offset": np.full(xd.size, 1.0 if b == 0 else 0.0),
                "shift": dshift,
                "stretch": dstretch,
            }
            rows.append(
                np.column_stack([cols[k] for k in self.kinds])
                if self.kinds
                else np.zeros((xd.size, 0))
            )
        return np.vstack(rows)
