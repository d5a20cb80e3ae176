"""Frequency continuation of Gauss-Newton: fit the force records low-passed first.

Full-waveform inversion in seismology (Bunks et al., 1995) fits low frequencies first: long
wavelengths depend more linearly on smooth model changes, so a fit at a low cutoff lands nearer
the basin of the full-band fit. Here each stage sees every force record (and the simulation)
through a further zero-phase low-pass at the stage's cutoff, with data points at that cutoff's
Nyquist spacing and the noise covariance of the composed filter; static data are unchanged.
"""

from __future__ import annotations

import functools

from common.errors import UserError
from common.lowpass import lowpass
from inverse.record_observation import RecordObservation
from inverse.residuals import ObservationSet

__all__ = ["continuation_cutoffs", "low_passed_observations"]


def low_passed_observations(obs: ObservationSet, cutoff_hz: float) -> ObservationSet:
    """``obs`` with every force record seen through a further low-pass at ``cutoff_hz`` (Hz)."""
    if not cutoff_hz > 0:
        raise UserError(f"config: gn.cutoffs: must be > 0 Hz, got {cutoff_hz}")
    band = functools.partial(lowpass, cutoff_hz=float(cutoff_hz))
    out = []
    for o in obs.observations:
        if isinstance(o, RecordObservation):
            if o.blocks[1:]:  # the contact-height block is kept at full band
                raise UserError(f"{o.name}: frequency continuation with a contact-height trace")
            o = o.low_passed(cutoff_hz, band)
        out.append(o)
    return ObservationSet(out)


def continuation_cutoffs(cutoffs, obs: ObservationSet) -> tuple[float, ...]:
    """The continuation stages (Hz) that apply to ``obs``: ``cutoffs`` when the data include a
    force record and no record carries a contact-height trace (whose block is not low-passed:
    such data go straight to the full-band fit), else none."""
    if not obs.dynamic:
        return ()
    for o in obs.observations:
        if isinstance(o, RecordObservation) and o.blocks[1:]:
            return ()
    return tuple(float(c) for c in cutoffs)
