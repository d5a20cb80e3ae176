"""Figure of an identifiability result (``catenary identifiability``): posterior std along the
track for each observation set, droppers per wire and mast parameters, and the data-worth picks."""

from __future__ import annotations

import os

import numpy as np


def plot_identifiability(ds, out_png: str | os.PathLike) -> None:
    """Top: dropper posterior std (mm, log) against x (m) per observation set (wire 1 solid,
    wire 2 dashed), the prior dotted, the data-worth picks as ticks. Bottom: the mast
    parameters' posterior std (mm, log) against x, one marker per kind."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kind = ds.parameter_kind.values.astype(str)
    names = ds.parameter.values.astype(str)
    x = ds.parameter_x.values
    std = 1e3 * ds.posterior_std.values
    sets = [str(s) for s in ds.observation_set.values]
    fig, ax = plt.subplots(2, 1, figsize=(11, 8), constrained_layout=True, sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    drop = kind == "L_d"
    for k, label in enumerate(sets):
        c = colors[k % len(colors)]
        for wire, style in (("w1", "-"), ("w2", "--")):
            sel = drop & np.char.endswith(names, wire)
            if sel.any():
                o = np.argsort(x[sel])
                ax[0].semilogy(x[sel][o], std[k, sel][o], style, color=c, marker=".",
                               label=label if wire == "w1" else None)  # fmt: skip
        marks = {"H_mw": "o", "H_sa": "s", "Y_sa": "^"}
        for kd, m in marks.items():
            sel = kind == kd
            if sel.any():
                ax[1].semilogy(x[sel], std[k, sel], m, color=c, ls="none",
                               label=kd if k == 0 else None)  # fmt: skip
    if drop.any():
        ax[0].semilogy(np.sort(x[drop]), 1e3 * ds.prior_std.values[drop][np.argsort(x[drop])],
                       ":", color="0.4", label="prior")  # fmt: skip
    if "worth_x" in ds:
        for i, xv in enumerate(ds.worth_x.values):
            ax[0].axvline(float(xv), color="0.7", lw=0.8, zorder=0)
            if i < 5:
                ax[0].text(float(xv), ax[0].get_ylim()[1], str(i + 1), fontsize=7, va="top")
    ax[0].set_ylabel("dropper posterior std (mm)")
    ax[0].set_title(
        f"identifiability of {ds.attrs.get('case', '')} at {ds.attrs.get('geometry', '')} "
        f"(wire 1 solid, wire 2 dashed; lines: data-worth picks"
        f"{' on ' + ds.attrs['worth_base'] if 'worth_base' in ds.attrs else ''})",
        fontsize=9,
    )
    ax[0].legend(loc="best", fontsize="small")
    ax[1].set_ylabel("mast parameter posterior std (mm)")
    ax[1].set_xlabel("x along the track (m)")
    if (~drop).any():
        ax[1].legend(loc="best", fontsize="small", title="same colours as above")
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
