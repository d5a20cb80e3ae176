"""Identifiability of the twin-wire dropper lengths from the contact force.

Hypothesis: the pantograph head is one vertical DOF pressing both contact wires through two
penalty springs, and the two wires are mechanically near-identical, so the TOTAL contact force
depends to first order only on the sum (w1 + w2) of the two wires' dropper deviations at a
position; the difference (w1 - w2) enters only through nonlinearities (one wire losing contact,
slack droppers). This script measures it on one span at the as-designed geometry (or, with
``--base-seed``, at an as-built one):

(a) per dropper position, the RMS over the analysis sector of d(filtered total force)/d(dir)
    for dir = S = (e_w1 + e_w2)/sqrt(2) and D = (e_w1 - e_w2)/sqrt(2) (central differences,
    N/mm), and D/S;
(b) singular values of the span's Jacobian (RMS-normalised: a singular value is the ErrorFc, in
    N, of a 1 mm step along its singular vector), full and restricted to the S and to the D
    directions. (S_p, D_p) is an orthonormal rotation of (w1_p, w2_p), so the singular values
    of [J_S | J_D] are those of the Jacobian in the per-wire parameters;
(c) nonlinear scan at the middle pair: ErrorFc between the design and the design with
    w1 += a, w2 -= a (antisymmetric) or w1 += a, w2 += a (symmetric), a = 1, 5, 10, 25 mm,
    and between (+a, -a) and (-a, +a): the pair with its wires exchanged;
(d) (a) and (b) for the per-wire filtered contact forces (``contact_force_wire``): what a
    per-wire measurement would see.

``--pair-correlation``: mean and std of the filtered contact force over the analysis sector for
the as-designed catenary, the paper's Table 3 brackets alone, and the as-built reference of
``catenary synth`` (``problem.parameters.as_built_reference``: Table 3 + droppers of the identified
spans uniform in +-25 mm, seeds 1..N) with the droppers drawn independently per wire (as synth
does) or with ``dropper_draw='paired'`` (``synth --dropper-draw paired``: wire 2 gets wire 1's
draw, the same deviation for both wires of a position).

Diagnostics: ``--base-seed N`` linearises about the as-built reference of seed N instead of
the design (the geometry the identification has to converge to); ``--no-slack`` runs every
simulation with linear droppers (to separate the dropper-slack from the contact nonlinearity).

Usage::

    python -m studies.identifiability [--case ca220-small] [--span S] [--n-modes N |
        --f-max HZ] [--step 0.001] [--pair P] [--base-seed N] [--no-slack]
    python -m studies.identifiability --pair-correlation [--seeds 3] [--case ca220
        --n-modes 12000]

Everything runs through the project's APIs (``problem.setup.shared_setup``,
``problem.forward.CatenaryForward``, ``fem.signal.lowpass``, ``inverse.objective.error_fc``,
``problem.parameters.as_built_reference``); nothing of the physics is re-implemented here.
``tests/test_identifiability.py`` asserts the design-point result of (a) and (d).
"""

from __future__ import annotations

import argparse
import os
import resource
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SQRT1_2 = np.sqrt(0.5)
AMPLITUDES_MM = (1.0, 5.0, 10.0, 25.0)


@dataclass
class Probe:
    """Runs the forward on the full parameter layout and returns forces in the analysis sector.

    ``forces(theta_full)`` gives the filtered total contact force (n,) and the filtered per-wire
    forces (2, n) on the identification's sample grid restricted to the analysis sector, plus
    the run's dataset.
    """

    setup: object  # problem.setup.ForwardSetup
    forward: object  # problem.forward.CatenaryForward
    window: object  # inverse.objective.Window (the analysis sector)
    x: np.ndarray  # (n,) sample positions in the sector (m)
    slack: bool = True  # False: linear droppers (fem.dynamics.simulate(slack=False))
    n_runs: int = 0

    @classmethod
    def build(cls, setup, slack: bool = True) -> Probe:
        from inverse.objective import Window
        from problem.forward import CatenaryForward, sample_grid

        case = setup.case
        a0, a1 = case.simulation.analysis_masts
        window = Window("global", float(case.mast_x[a0 - 1]), float(case.mast_x[a1 - 1]))
        grid = sample_grid(setup)
        fwd = CatenaryForward(setup, setup.layout_full, grid, restart=False)
        return cls(setup, fwd, window, grid[window.mask(grid)], slack)

    def run(self, theta_full: np.ndarray):
        """The forward's run (no restart); with ``slack=False`` the same run, linear droppers."""
        theta_full = np.asarray(theta_full, float)
        if self.slack:
            return self.forward.run(theta_full)
        from fem.dynamics import simulate
        from fem.run_settings import RunSettings

        s = self.setup
        static = self.forward.static_state(theta_full)
        settings = RunSettings(n_modes=s.n_modes, slack=False)
        return simulate(s.model, static, s.basis, settings, basis_static=s.nominal)

    def forces(self, theta_full: np.ndarray):
        from fem.signal import lowpass

        ds = self.run(theta_full)
        self.n_runs += 1
        grid = self.forward.x_grid
        m = self.window.mask(grid)
        total = self.forward.force(ds)[m]
        dt = float(ds.attrs["time_step_s"])
        f_cut = self.setup.case.simulation.filter_cutoff_hz
        raw = ds.contact_force_wire.values  # (time, wire), raw
        wire = np.stack(
            [np.interp(grid, ds.x.values, lowpass(raw[:, w], dt, f_cut))[m] for w in range(2)]
        )
        return total, wire, ds


def pairs_of_span(layout, span: int) -> list[tuple[int, int, int]]:
    """(position, index of w1, index of w2) in ``layout`` for each dropper position of a span."""
    out = []
    for names in layout.pairs(span):
        by_wire = {layout[n].wire: layout.index(n) for n in names}
        if set(by_wire) != {1, 2}:
            raise ValueError(f"span {span}: pair {names} does not hold one dropper per wire")
        out.append((layout[names[0]].position, by_wire[1], by_wire[2]))
    if not out:
        raise ValueError(f"span {span} has no droppers in the layout")
    return out


def pair_sensitivity(
    probe: Probe, i1: int, i2: int, step: float, base=None, directions=("S", "D")
) -> dict:
    """Central-difference derivatives of the sector forces along S and D of one dropper pair.

    S = (e_i1 + e_i2)/sqrt 2, D = (e_i1 - e_i2)/sqrt 2 (unit vectors of the full layout); the
    runs are ``base +- step * dir``. Returns, per direction, ``total`` (n,) and ``wire`` (2, n):
    the derivatives in N per m, and ``plus``/``minus``: the (total, wire) forces of the runs.
    """
    n = len(probe.setup.layout_full)
    base = np.zeros(n) if base is None else np.asarray(base, float)
    out = {}
    for name in directions:
        v = np.zeros(n)
        v[i1], v[i2] = SQRT1_2, (SQRT1_2 if name == "S" else -SQRT1_2)
        tp, wp, _ = probe.forces(base + step * v)
        tm, wm, _ = probe.forces(base - step * v)
        out[name] = {
            "total": (tp - tm) / (2 * step),
            "wire": (wp - wm) / (2 * step),
            "plus": (tp, wp),
            "minus": (tm, wm),
        }
    return out


def rms(a, axis=-1) -> np.ndarray:
    return np.sqrt(np.mean(np.square(a), axis=axis))


def singular_values(columns: list[np.ndarray], n_samples: int | None = None) -> np.ndarray:
    """Singular values of the Jacobian whose columns are ``columns`` (N/mm), divided by
    sqrt(n_samples) (default: the column length), so that a singular value is the ErrorFc (N)
    of a 1 mm step along its singular vector. For per-wire columns (both wires stacked) pass
    the number of samples per wire: the error is then sqrt(ErrorFc_w1^2 + ErrorFc_w2^2)."""
    J = np.column_stack(columns) / np.sqrt(n_samples or len(columns[0]))
    return np.linalg.svd(J, compute_uv=False)


def weakest_directions(JS, JD, pairs, n_weak: int = 3):
    """The ``n_weak`` least observable unit directions of the span: (sigma (N/mm), share of the
    direction in the sum directions, per-position (w1, w2) components)."""
    J = np.column_stack(JS + JD) / np.sqrt(len(JS[0]))
    _, sig, vt = np.linalg.svd(J, full_matrices=False)
    n = len(pairs)
    out = []
    for k in range(len(sig) - 1, len(sig) - 1 - n_weak, -1):
        cs, cd = vt[k, :n], vt[k, n:]
        sgn = 1.0 if (cs + cd)[np.argmax(np.abs(cs + cd))] >= 0 else -1.0
        w = sgn * np.column_stack([cs + cd, cs - cd]) * SQRT1_2
        out.append((float(sig[k]), float(np.sum(cs**2)), w))
    return out


def fmt_sv(s: np.ndarray) -> str:
    return " ".join(f"{v:.3g}" for v in s)


def contact_fractions(ds, window) -> tuple[float, float, int]:
    """Over the sector: % of samples where only one wire touches (raw per-wire force <= 0),
    % where none does, and the largest number of slack droppers."""
    m = window.mask(ds.x.values)
    lost = ds.contact_force_wire.values[m] <= 0.0
    one = 100.0 * float(np.mean(lost[:, 0] ^ lost[:, 1]))
    none = 100.0 * float(np.mean(lost[:, 0] & lost[:, 1]))
    return one, none, int(ds.n_slack_droppers.values[m].max())


def contact_summary(ds, window) -> str:
    one, none, slack = contact_fractions(ds, window)
    return (
        f"one wire only in contact {one:.2f} % of the sector, none {none:.2f} %, "
        f"max slack droppers {slack}"
    )


def run_identifiability(args, setup) -> None:
    from inverse.objective import error_fc

    probe = Probe.build(setup, slack=not args.no_slack)
    layout = setup.layout_full
    case = setup.case
    span = args.span if args.span is not None else case.identified_spans[0]
    pairs = pairs_of_span(layout, span)
    h = args.step
    mm = 1e-3  # N/m -> N/mm
    if args.base_seed is None:
        base, label = layout.zeros(), "as designed"
    else:
        from problem.parameters import as_built_reference

        base = as_built_reference(case, args.base_seed)  # what `catenary synth --seed` uses
        label = f"as built, seed {args.base_seed} (problem.parameters.as_built_reference)"
    f0, w0, ds0 = probe.forces(base)
    print(
        f"{label}{'' if probe.slack else ' (linear droppers: --no-slack)'}: sector "
        f"{probe.window.x0:.1f}..{probe.window.x1:.1f} m, {len(probe.x)} samples; filtered total "
        f"force mean {f0.mean():.1f} N, std {f0.std():.1f} N; per wire mean "
        f"{w0[0].mean():.1f} / {w0[1].mean():.1f} N"
    )
    print(f"  {contact_summary(ds0, probe.window)}")
    print(
        f"  filtered per-wire forces sum to the filtered total within "
        f"{np.max(np.abs(w0.sum(axis=0) - f0)):.2g} N"
    )

    # (a) and (d): S and D sensitivities per position, at h and (D only) at h/10
    sens, fine = {}, {}
    for p, i1, i2 in pairs:
        sens[p] = pair_sensitivity(probe, i1, i2, h, base)
        fine[p] = pair_sensitivity(probe, i1, i2, h / 10, base, directions=("D",))["D"]
    print(
        f"\n(a) span {span}: RMS over the sector of d(filtered TOTAL contact force)/d(direction), "
        f"N/mm, central differences with step h = {1e3 * h:g} mm along the unit direction "
        f"(and h/10 for D); 'D even' = RMS of (F(+hD) + F(-hD) - 2 F(0)) / (2h), the part a "
        f"central difference cancels"
    )
    print(
        f"{'pos':>4} {'x (m)':>8} {'S':>9} {'D':>9} {'D/S':>8} {'D h/10':>9} {'D/S h/10':>9} "
        f"{'D even':>9}"
    )
    ratios, ratios_fine = [], []
    for p, i1, _ in pairs:
        s = rms(sens[p]["S"]["total"]) * mm
        d = rms(sens[p]["D"]["total"]) * mm
        df = rms(fine[p]["total"]) * mm
        tp, tm = sens[p]["D"]["plus"][0], sens[p]["D"]["minus"][0]
        even = rms((tp + tm - 2 * f0) / (2 * h)) * mm
        ratios.append(d / s)
        ratios_fine.append(df / s)
        print(
            f"{p:>4} {layout.parameters[i1].x:8.2f} {s:9.4g} {d:9.4g} {d / s:8.3g} {df:9.4g} "
            f"{df / s:9.3g} {even:9.4g}"
        )
    print(
        f"     D/S over the span: median {np.median(ratios):.3g}, max {np.max(ratios):.3g} "
        f"(h/10: median {np.median(ratios_fine):.3g}, max {np.max(ratios_fine):.3g})"
    )

    # (b) singular values of the span's Jacobian (total force)
    JS = [sens[p]["S"]["total"] * mm for p, _, _ in pairs]
    JD = [sens[p]["D"]["total"] * mm for p, _, _ in pairs]
    JDf = [fine[p]["total"] * mm for p, _, _ in pairs]
    s_full, s_s, s_d = singular_values(JS + JD), singular_values(JS), singular_values(JD)
    print(
        f"\n(b) singular values of the RMS-normalised Jacobian of the filtered TOTAL force, "
        f"span {span} ({len(pairs)} positions x 2 wires; N of ErrorFc per mm along the singular "
        f"vector; step h)"
    )
    print(f"  full ({len(s_full)}):     {fmt_sv(s_full)}")
    print(f"  sum dirs ({len(s_s)}):  {fmt_sv(s_s)}")
    print(f"  diff dirs ({len(s_d)}): {fmt_sv(s_d)}")
    print(f"  diff dirs, h/10:  {fmt_sv(singular_values(JDf))}")
    print(f"  full, D at h/10:  {fmt_sv(singular_values(JS + JDf))}")
    print(
        f"  condition number: full {s_full[0] / s_full[-1]:.3g}, sum {s_s[0] / s_s[-1]:.3g}; "
        f"largest diff / smallest sum singular value {s_d[0] / s_s[-1]:.3g}"
    )
    e = args.error_level
    lim = e / (1e3 * layout.parameters[pairs[0][1]].upper)
    print(
        f"  at ErrorFc {e:g} N a direction with sigma < {lim:.3g} N/mm (= {e:g} N / 25 mm) is "
        f"not resolved within the bounds: {int(np.sum(s_full < lim))} of {len(s_full)} "
        f"(sum {int(np.sum(s_s < lim))}, diff {int(np.sum(s_d < lim))})"
    )
    print("  weakest directions (unit vectors; components w1/w2 per position):")
    for sig, share, w in weakest_directions(JS, JD, pairs):
        comp = " ".join(f"{a:+.2f}/{b:+.2f}" for a, b in w)
        print(
            f"  sigma {sig:.3g} N/mm ({e / sig:.0f} mm at {e:g} N), {100 * share:.0f} % sum: {comp}"
        )

    # (c) nonlinear scan at the middle pair
    p_mid = args.pair if args.pair is not None else pairs[(len(pairs) - 1) // 2][0]
    _, i1, i2 = next(t for t in pairs if t[0] == p_mid)
    s_mid = rms(sens[p_mid]["S"]["total"]) * mm
    d_mid = rms(fine[p_mid]["total"]) * mm
    print(
        f"\n(c) span {span} position {p_mid} ({layout.parameters[i1].name}, "
        f"{layout.parameters[i2].name}): ErrorFc (N) of the filtered total force against the "
        f"base for w1 += a, w2 -= a (antisym) and w1 += a, w2 += a (sym); lin = the linear "
        f"prediction a*sqrt2*RMS slope of (a) (D at h/10); swap = ErrorFc between "
        f"base + (a, -a) and base + (-a, +a) (at the design: the same pair with its wires "
        f"exchanged); wire = max over the wires of the RMS change of the filtered per-wire force"
    )
    print(
        f"{'a (mm)':>7} {'antisym':>8} {'lin':>7} {'swap':>7} {'wire':>7} {'sym':>8} {'lin':>7} "
        f"{'wire':>7} {'anti/sym':>8}  one-wire contact (antisym; base "
        f"{contact_fractions(ds0, probe.window)[0]:.2f} %)"
    )
    prev = None
    for a_mm in AMPLITUDES_MM:
        a = a_mm * 1e-3
        row = {}
        for name, (s1, s2) in (("anti", (1, -1)), ("swap", (-1, 1)), ("sym", (1, 1))):
            th = base.copy()
            th[i1] += s1 * a
            th[i2] += s2 * a
            f, w, ds = probe.forces(th)
            row[name] = (f, w, contact_fractions(ds, probe.window)[0])
        ea = error_fc(row["anti"][0], f0, probe.x, probe.window)
        es = error_fc(row["sym"][0], f0, probe.x, probe.window)
        ew = error_fc(row["anti"][0], row["swap"][0], probe.x, probe.window)
        wa = float(np.max(rms(row["anti"][1] - w0)))
        ws = float(np.max(rms(row["sym"][1] - w0)))
        print(
            f"{a_mm:7g} {ea:8.4g} {a_mm * np.sqrt(2) * d_mid:7.3g} {ew:7.3g} {wa:7.4g} "
            f"{es:8.4g} {a_mm * np.sqrt(2) * s_mid:7.3g} {ws:7.4g} {ea / es:8.3g}  "
            f"{row['anti'][2]:.2f} % (swap {row['swap'][2]:.2f} %)"
        )
        if prev is not None:
            pa, (pe_a, pe_s) = prev
            k = np.log(a_mm / pa)
            print(
                f"{'':7} exponent of ErrorFc in a from {pa:g} mm: antisym "
                f"{np.log(ea / pe_a) / k:.2f}, sym {np.log(es / pe_s) / k:.2f}"
            )
        prev = (a_mm, (ea, es))

    # (d) per-wire forces
    print(
        f"\n(d) span {span}: RMS over the sector of d(filtered PER-WIRE contact force)/d(dir), "
        f"N/mm, step h (wire 1, wire 2); D/S per wire"
    )
    print(f"{'pos':>4} {'S w1':>9} {'S w2':>9} {'D w1':>9} {'D w2':>9} {'D/S w1':>8} {'D/S w2':>8}")
    ratios_wire = []
    for p, _, _ in pairs:
        s = rms(sens[p]["S"]["wire"]) * mm
        d = rms(sens[p]["D"]["wire"]) * mm
        ratios_wire.append(d / s)
        print(
            f"{p:>4} {s[0]:9.4g} {s[1]:9.4g} {d[0]:9.4g} {d[1]:9.4g} "
            f"{d[0] / s[0]:8.3g} {d[1] / s[1]:8.3g}"
        )
    print(f"     D/S per wire over the span: min {np.min(ratios_wire):.3g}")
    wS = [np.concatenate(sens[p]["S"]["wire"]) * mm for p, _, _ in pairs]
    wD = [np.concatenate(sens[p]["D"]["wire"]) * mm for p, _, _ in pairs]
    n = len(probe.x)
    w_full, w_s, w_d = (singular_values(c, n) for c in (wS + wD, wS, wD))
    print(
        f"  singular values with both per-wire forces as the observation (error "
        f"sqrt(ErrorFc_w1^2 + ErrorFc_w2^2), N per mm):\n"
        f"  full ({len(w_full)}):     {fmt_sv(w_full)}\n"
        f"  sum dirs ({len(w_s)}):  {fmt_sv(w_s)}\n"
        f"  diff dirs ({len(w_d)}): {fmt_sv(w_d)}\n"
        f"  smallest diff-direction singular value: per-wire {w_d[-1]:.3g} vs total {s_d[-1]:.3g} "
        f"({w_d[-1] / s_d[-1]:.3g}x)"
    )
    print(f"\n{probe.n_runs} simulations")


def run_pair_correlation(args, setup) -> None:
    from problem.parameters import as_built_reference

    probe = Probe.build(setup, slack=not args.no_slack)
    layout = setup.layout_full
    case = setup.case
    s0, s1 = case.identified_spans

    def stats(label: str, theta: np.ndarray) -> float:
        f, _, ds = probe.forces(theta)
        d = [
            abs(theta[i1] - theta[i2])
            for s in range(s0, s1 + 1)
            for _, i1, i2 in pairs_of_span(layout, s)
        ]
        print(
            f"{label:<34} {f.mean():7.1f} {f.std():7.1f} {f.max():7.1f} {f.min():7.1f} "
            f"{float(ds.contact_loss_percent):7.2f} {1e3 * np.mean(d):8.1f} "
            f"{contact_fractions(ds, probe.window)[0]:8.2f}"
        )
        return f.std()

    print(
        f"case {case.name}: filtered contact force over the analysis sector "
        f"{probe.window.x0:.1f}..{probe.window.x1:.1f} m ({len(probe.x)} samples); droppers "
        f"of spans {s0}..{s1} uniform in +-25 mm (problem.parameters.as_built_reference)"
    )
    print(
        f"{'geometry':<34} {'mean':>7} {'std':>7} {'max':>7} {'min':>7} {'loss %':>7} "
        f"{'|w1-w2|':>8} {'1-wire %':>8}\n(N; loss = raw total force <= 0; mean |w1-w2| "
        f"over the identified pairs, mm; 1-wire = only one wire in contact)"
    )
    stats("as designed", layout.zeros())
    brackets = as_built_reference(case, 1)
    for i, p in enumerate(layout.parameters):
        if p.kind == "L_d":
            brackets[i] = 0.0
    if np.any(brackets):
        stats("Table 3 brackets only", brackets)
    else:
        print("(no Table 3 mast in this case: the as-built reference has droppers only)")
    std_ind, std_pair = [], []
    for seed in range(1, args.seeds + 1):
        theta = as_built_reference(case, seed)  # exactly what `catenary synth --seed` uses
        std_ind.append(stats(f"seed {seed}, independent per wire", theta))
        paired = as_built_reference(case, seed, dropper_draw="paired")  # `synth --dropper-draw`
        std_pair.append(stats(f"seed {seed}, same for both wires", paired))
    print(
        f"{'paper, as built':<34} {142.0:7.1f} {23.7:7.1f}\n"
        f"std over seeds 1..{args.seeds}: independent {np.mean(std_ind):.1f} N "
        f"(range {min(std_ind):.1f}..{max(std_ind):.1f}), same for both wires "
        f"{np.mean(std_pair):.1f} N (range {min(std_pair):.1f}..{max(std_pair):.1f})"
    )
    print(f"\n{probe.n_runs} simulations")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="ca220-small")
    ap.add_argument("--span", type=int, default=None, help="default: first identified span")
    ap.add_argument("--pair", type=int, default=None, help="position of (c) (default: middle)")
    ap.add_argument("--n-modes", type=int, default=None)
    ap.add_argument("--f-max", type=float, default=None, help="Hz (default: the CLI's 60 Hz)")
    ap.add_argument("--element-size", type=float, default=None)
    ap.add_argument("--step", type=float, default=1e-3, help="finite-difference step (m)")
    ap.add_argument("--cache-dir", default=None, help="modal basis cache (default: the CLI's)")
    ap.add_argument("--no-slack", action="store_true", help="linear droppers (diagnostic)")
    ap.add_argument(
        "--error-level", type=float, default=2.6,
        help="N; ErrorFc at which to count unresolved directions (default: the final error of "
        "the A4 run on ca220-small in docs/bayesian-optimisation.md)",
    )  # fmt: skip
    ap.add_argument(
        "--base-seed", type=int, default=None,
        help="linearise about the as-built reference of this seed instead of the design",
    )  # fmt: skip
    ap.add_argument("--pair-correlation", action="store_true")
    ap.add_argument("--seeds", type=int, default=3, help="--pair-correlation: seeds 1..N")
    args = ap.parse_args(argv)
    if not 0.0 < args.step <= 0.025:
        ap.error("--step: must be in (0, 0.025] m")
    t0 = time.perf_counter()
    print("command: " + shlex.join([sys.executable, *sys.argv]))
    from problem.setup import shared_setup
    from problem.spec import ForwardSpec

    cache = args.cache_dir or os.environ.get(
        "CATENARY_CACHE_DIR", str(Path.home() / ".cache" / "catenary")
    )
    setup = shared_setup(
        ForwardSpec(args.case, args.element_size, args.n_modes, args.f_max, cache_dir=cache)
    )
    b = setup.basis
    print(
        f"{setup.case.name}: {setup.model.n_dof} DOFs, {b.n_modes} modes up to "
        f"{b.frequency_hz[-1]:.1f} Hz; setup {time.perf_counter() - t0:.1f} s"
    )
    if args.pair_correlation:
        run_pair_correlation(args, setup)
    else:
        run_identifiability(args, setup)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"wall time {time.perf_counter() - t0:.1f} s, peak RSS {rss:.0f} MiB")


if __name__ == "__main__":
    main()
