"""What a force record's samples are: the raw force, or the force after a stated low-pass.

A measuring pantograph records the raw contact force; the paper compares forces after a 20 Hz
low-pass. The comparison must put the measured and the simulated force through one observation
operator. With the model's filter ``H`` (the case's zero-phase Butterworth) and a record's own
filter ``R``:

- a raw record is filtered by ``H`` (at its own sampling rate, before it is put on the model
  grid), as the simulated force is: both sides see ``H``;
- a record filtered by ``H`` itself is compared as it is: both sides see ``H``;
- a record filtered by another known filter ``R`` gets ``H`` as well, and the simulated force
  (already through ``H``) gets ``R``: both sides see ``R H`` (linear time-invariant filters
  commute);
- a record filtered by an unknown filter cannot be compared, and is refused.

A filter is stated by three fields (netCDF attributes of the force variable, or ``# key = value``
comments of a CSV): ``lowpass_hz`` (Hz), ``lowpass_kind`` (one of :data:`KINDS`) and
``lowpass_order`` (1..12).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.errors import UserError

__all__ = [
    "KINDS",
    "RecordFilter",
    "high_band_fraction",
    "model_filter",
    "stated_filter",
]

# kind -> how the Butterworth sections run: forward and backward (no delay, twice the roll-off)
# or forward only (a causal, real-time acquisition filter, which delays the signal)
KINDS = ("butterworth-zero-phase", "butterworth-causal")
_ALIASES = {
    "butterworth-zero-phase": "butterworth-zero-phase",
    "butterworth-zerophase": "butterworth-zero-phase",
    "zero-phase-butterworth": "butterworth-zero-phase",
    "butterworth-filtfilt": "butterworth-zero-phase",
    "butterworth-causal": "butterworth-causal",
    "causal-butterworth": "butterworth-causal",
}
FIELDS = ("lowpass_hz", "lowpass_kind", "lowpass_order")


@dataclass(frozen=True)
class RecordFilter:
    """A Butterworth low-pass: ``kind`` (:data:`KINDS`), ``cutoff_hz`` (Hz, -3 dB of one pass)
    and ``order`` (of one pass)."""

    kind: str
    cutoff_hz: float
    order: int

    def apply(self, signal: np.ndarray, dt: float) -> np.ndarray:
        """The filtered ``signal`` (samples every ``dt`` s); a causal filter starts in its steady
        state for the first sample (as if it had run on that value before the record)."""
        from scipy.signal import butter, sosfilt, sosfilt_zi, sosfiltfilt

        fs = 1.0 / float(dt)
        if not 0.0 < self.cutoff_hz < 0.5 * fs:
            raise UserError(
                f"filter: lowpass_hz: {self.cutoff_hz:g} Hz must be below the Nyquist frequency "
                f"{0.5 * fs:g} Hz of samples every {dt:g} s"
            )
        sos = butter(self.order, self.cutoff_hz, btype="low", fs=fs, output="sos")
        x = np.asarray(signal, dtype=float)
        if self.kind == "butterworth-zero-phase":
            return sosfiltfilt(sos, x)
        # a real-time filter ran before the first sample: start it at rest at that value
        return sosfilt(sos, x, zi=sosfilt_zi(sos) * x[0])[0]

    def same_as(self, other: RecordFilter) -> bool:
        """Whether both are one filter (kind, order, cutoff within 1e-9 Hz)."""
        return (
            self.kind == other.kind
            and self.order == other.order
            and abs(self.cutoff_hz - other.cutoff_hz) <= 1e-9
        )

    def describe(self) -> str:
        return f"{self.kind} order {self.order} at {self.cutoff_hz:g} Hz"


def model_filter(cutoff_hz: float) -> RecordFilter:
    """The filter the simulated force goes through: the case's zero-phase Butterworth of order 4
    (:func:`common.lowpass.lowpass`) at ``cutoff_hz`` (Hz)."""
    return RecordFilter("butterworth-zero-phase", float(cutoff_hz), 4)


def stated_filter(src: str, field: str, values: dict) -> RecordFilter | None:
    """The filter stated by ``values`` (``lowpass_hz``, ``lowpass_kind``, ``lowpass_order``),
    None when none of the three is given; a partial or unknown statement is a UserError that
    names ``src`` and ``field`` and asks for the raw signal or the missing fields."""
    given = {k: values[k] for k in FIELDS if k in values and values[k] is not None}
    if not given:
        return None
    missing = [k for k in FIELDS if k not in given]
    if missing:
        raise UserError(
            f"{src}: {field}: a filtered force needs its filter stated in full "
            f"({', '.join(FIELDS)}); missing {', '.join(missing)}. Give the raw force instead, "
            f"or state the filter (lowpass_kind one of {', '.join(KINDS)})"
        )
    kind = str(given["lowpass_kind"]).strip().lower().replace("_", "-").replace(" ", "-")
    if kind not in _ALIASES:
        raise UserError(
            f"{src}: {field}: lowpass_kind {given['lowpass_kind']!r} is a filter the tool cannot "
            f"reproduce (known: {', '.join(KINDS)}); give the raw force instead"
        )
    try:
        cutoff = float(np.asarray(given["lowpass_hz"]).ravel()[0])
        order_f = float(np.asarray(given["lowpass_order"]).ravel()[0])
    except (TypeError, ValueError, IndexError):
        raise UserError(
            f"{src}: {field}: lowpass_hz and lowpass_order must be numbers, got "
            f"{given['lowpass_hz']!r} and {given['lowpass_order']!r}"
        ) from None
    if not (np.isfinite(cutoff) and cutoff > 0):
        raise UserError(f"{src}: {field}: lowpass_hz must be > 0 Hz, got {given['lowpass_hz']!r}")
    if order_f != int(order_f) or not 1 <= int(order_f) <= 12:
        raise UserError(
            f"{src}: {field}: lowpass_order must be an integer in 1..12, got "
            f"{given['lowpass_order']!r}"
        )
    return RecordFilter(_ALIASES[kind], cutoff, int(order_f))


def high_band_fraction(signal: np.ndarray, dt: float, above_hz: float) -> float:
    """Share (0..1) of the variance of ``signal`` (samples every ``dt`` s) above ``above_hz``
    (Hz), from its periodogram with a Hann window; 0 for a constant signal."""
    x = np.asarray(signal, dtype=float)
    x = (x - x.mean()) * np.hanning(x.size)
    p = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, dt)
    total = float(p[1:].sum())
    return float(p[f > above_hz].sum() / total) if total > 0 else 0.0
