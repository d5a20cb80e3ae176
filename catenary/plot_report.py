"""The report's figure of an identification result: along the track (x in m, masts marked)
the contact-wire height of each wire — design, estimate with its 95 % band from the posterior,
the truth when known — with the survey points; under it the measured and the fitted filtered
force with the residual; the estimate of each parameter with its 2 sigma bar beside the truth;
and ErrorFc against simulations where the file has it (the paper's Figure 8)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from common.errors import UserError
from problem.report import IdentificationResult, contact_wire_heights, posterior_samples

__all__ = ["plot_report"]

COLOURS = ("tab:blue", "tab:red")


def _mark_masts(ax, mast_x, x) -> None:
    for m in mast_x[(mast_x >= x[0]) & (mast_x <= x[-1])]:
        ax.axvline(m, color="0.8", lw=0.7)


def _heights_panel(ax, res: IdentificationResult, x: np.ndarray, n_samples: int):
    """Wire heights (mm) of design, estimate (+ band) and truth; the mast positions (m), or
    None when the result's case cannot be loaded (then the panel says so)."""
    thetas = [np.zeros_like(res.estimate), res.estimate]
    if res.truth is not None:
        thetas.append(res.truth)
    samples = posterior_samples(res, n_samples)
    try:
        z, mast_x = contact_wire_heights(res.case, res.names, thetas + samples, x)
    except UserError as e:
        warnings.warn(f"report: no wire heights ({e})", UserWarning, stacklevel=3)
        ax.text(0.5, 0.5, f"case {res.case!r} not available: no wire heights", ha="center",
                transform=ax.transAxes)  # fmt: skip
        return None
    for w in range(2):
        c = COLOURS[w]
        ax.plot(x, 1e3 * z[0, w], ":", color=c, lw=0.8, label=f"wire {w + 1} design")
        ax.plot(x, 1e3 * z[1, w], "-", color=c, lw=1.2, label=f"wire {w + 1} estimate")
        if samples:
            lo, hi = np.percentile(z[len(thetas) :, w], [2.5, 97.5], axis=0)
            ax.fill_between(x, 1e3 * lo, 1e3 * hi, color=c, alpha=0.25, lw=0)
        if res.truth is not None:
            ax.plot(x, 1e3 * z[2, w], "--", color="k", lw=0.8, label="truth" if w == 0 else None)
    for xs, wire, quantity, value, std in res.survey:
        if quantity == "height" and wire in ("contact1", "contact2"):
            c = COLOURS[0 if wire == "contact1" else 1]
            ax.errorbar(xs, 1e3 * value, yerr=2e3 * std, fmt="o", ms=3, color=c, lw=0.8)
    ax.set_ylabel("contact wire height (mm)")
    band = ", band: 95 % of the posterior" if samples else ""
    ax.set_title(f"{res.algorithm} on {res.case}: contact-wire heights{band}; survey +-2 sigma")
    ax.legend(fontsize=7, ncol=3)
    _mark_masts(ax, mast_x, x)
    return mast_x


def _force_panel(ax, res: IdentificationResult, mast_x, x: np.ndarray) -> None:
    if res.force is None:
        ax.text(0.5, 0.5, "no force trace in this file", ha="center", transform=ax.transAxes)
    else:
        fx, measured, fitted = res.force
        ax.plot(fx, measured, "k-", lw=0.9, label="measured (filtered)")
        ax.plot(fx, fitted, "r--", lw=0.9, label="fitted")
        ax.plot(fx, fitted - measured, "-", color="tab:green", lw=0.8, label="residual")
        ax.legend(fontsize=7)
    if mast_x is not None:
        _mark_masts(ax, mast_x, x)
    ax.set_xlim(x[0], x[-1])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("contact force (N)")


def _parameter_panel(ax, res: IdentificationResult) -> None:
    k = np.arange(len(res.names))
    if res.truth is not None:
        ax.plot(k, 1e3 * res.truth, "ks", ms=4, mfc="none", label="truth")
    if res.std is not None:
        ax.errorbar(k, 1e3 * res.estimate, yerr=2e3 * res.std, fmt="r.", ms=5, lw=0.8,
                    label="estimate +- 2 sigma")  # fmt: skip
    else:
        ax.plot(k, 1e3 * res.estimate, "r.", ms=5, label="estimate")
    groups = res.groups
    for i in range(1, k.size):
        if groups[i] != groups[i - 1]:
            ax.axvline(i - 0.5, color="0.85", lw=0.8)
    ax.set_xlabel("parameter (in file order)")
    ax.set_ylabel("deviation (mm)")
    ax.legend(fontsize=7)


def plot_report(res: IdentificationResult, out_png: str | Path, n_samples: int = 16) -> None:
    """Write the figure to ``out_png``. The 95 % band of the wire heights is the spread of
    ``n_samples`` geometries drawn from the posterior (GN), each solved statically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    span = (float(res.x.min()) - 30.0, float(res.x.max()) + 30.0)
    if res.sector is not None:
        span = (max(span[0], res.sector[0]), min(span[1], res.sector[1]))
    x = np.linspace(span[0], span[1], 600)
    rows = 4 if res.error_history is not None else 3
    fig, axes = plt.subplots(rows, 1, figsize=(11, 3.2 * rows), constrained_layout=True)
    mast_x = _heights_panel(axes[0], res, x, n_samples)
    axes[0].set_xlim(x[0], x[-1])
    _force_panel(axes[1], res, mast_x, x)
    _parameter_panel(axes[2], res)
    if res.error_history is not None:
        sims, err = res.error_history
        ax = axes[3]
        ax.semilogy(sims, err, "o-", ms=3, label=res.algorithm)
        ax.set_xlabel("simulations")
        ax.set_ylabel("global ErrorFc (N)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
