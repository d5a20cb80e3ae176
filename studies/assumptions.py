"""Which assumed model values matter: one-at-a-time sensitivity of the sector statistics.

For each value of ``fem/cases/<case>.toml`` that the paper does not give (issue 13), the case
is varied over the range a designer would consider, one value at a time, and the sector
statistics of the 20 Hz filtered contact force (mean, std, max, min), the contact loss (%) and
the maximum steady-arm uplift are computed for

- the as-designed catenary, and
- the as-built references of ``catenary synth`` (``problem.parameters.as_built_reference``:
  Table 3 brackets + droppers of the identified spans uniform in +-25 mm) for seeds 1..N with
  the droppers drawn independently per wire and paired (both wires alike).

The seeds alone move the as-built std by several N, so an as-built effect is marked
significant (``*``) only when the change of the seed-mean exceeds the baseline's seed spread
(max - min over the seeds, per draw). An as-designed effect is marked when it exceeds 2 N.

A variant that changes mass, stiffness or geometry is written as a TOML case file
(``<out-dir>/cases/<variant>.toml``), loaded with ``fem.case.load_case`` (so it is validated
like any case) and gets its own form-finding and modal basis (cached by fingerprint). Speed
and pantograph variants keep the baseline's basis (the pantograph is not part of the FE
model); the script checks that such a variant's case differs only there.

``--check-variant NAME --check-n-modes 12000 [--check-base-modes FILE]`` repeats the baseline
and one variant with a larger basis and prints how much the *differences* (variant -
baseline) move: the truncation check of the sensitivity.

Usage (the measured table of docs/readme-assumptions.md)::

    python -m studies.assumptions --case ca220 --element-size 1 --f-max 30 \
        --no-static-correction [--seeds 3] [--only NAME ...] [--list] [--out-dir out/assumptions]
    python -m studies.assumptions --case ca220 --element-size 1 --f-max 30 \
        --no-static-correction --check-variant per-wire --check-n-modes 12000 \
        [--check-base-modes ~/.cache/catenary/modes-<fp>.nc]

The check runs at the case's own element size (0.5 m for ca220).

Results: ``<out-dir>/assumptions-<modes>.csv`` (one row per variant and geometry; finished
variants are kept, and a rerun of the same command continues with the others).
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import os
import resource
import shlex
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np

STATS = (
    ("mean_contact_force", "mean", 1.0),
    ("std_contact_force", "std", 1.0),
    ("max_contact_force", "max", 1.0),
    ("min_contact_force", "min", 1.0),
    ("contact_loss_percent", "loss%", 1.0),
    ("max_uplift_steady_arm", "uplift", 1e3),  # m -> mm
)
DRAWS = ("independent", "paired")
DESIGN_THRESHOLD_N = 2.0  # an as-designed change of the std beyond this is marked


def as_built_deviations(case, seed: int, draw: str):
    """The as-built deviations of ``catenary synth --seed SEED --dropper-draw DRAW``.

    The one place that knows where the as-built draw lives (problem.parameters)."""
    from problem.parameters import as_built_reference, layout_for, to_deviations

    theta = as_built_reference(case, seed, dropper_draw=draw)
    return to_deviations(case, layout_for(case), theta)


# --------------------------------------------------------------------------------------------
# Variants: edits of the case document
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Variant:
    """One assumed value set to one value."""

    name: str  # file-safe identifier, e.g. "presag-0"
    group: str  # the assumption, e.g. "presag"
    value: str  # the value, as printed
    edit: Callable[[dict], None] | None  # edits the TOML document in place (None: baseline)
    needs_basis: bool = True  # changes mass, stiffness or geometry: own form-finding + basis
    speed_factor: float = 1.0  # speed x this (no new basis)


def _set(section: str, key: str, value) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        doc[section][key] = value

    return edit


def _scale_supports(factor: float) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        for key in doc["supports"]:
            if "stiffness" in key:
                doc["supports"][key] *= factor

    return edit


def _scale_tensions(factor: float) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        doc["messenger"]["tension"] *= factor
        doc["contact"]["tension"] *= factor

    return edit


def _system_height(h: float) -> Callable[[dict], None]:
    """System height h at the masts; the anchor messenger height moves with it (the anchor
    system height stays what it was relative to the masts)."""

    def edit(doc: dict) -> None:
        delta = h - doc["layout"]["system_height"]
        doc["layout"]["system_height"] = h
        doc["anchors"]["messenger_height"] = round(doc["anchors"]["messenger_height"] + delta, 6)

    return edit


def _dropper_ends(delta: float) -> Callable[[dict], None]:
    """First and last droppers of every span ``delta`` m farther from the masts, the others
    evenly spaced between (the rule the case's positions were made with), rounded to the mm."""

    def edit(doc: dict) -> None:
        for span in doc["spans"]:
            xs = span["dropper_x"]
            if not xs:
                continue
            end = xs[0] + delta
            n = len(xs)
            if n == 1:
                span["dropper_x"] = [round(xs[0], 3)]
                continue
            pos = np.linspace(end, span["length"] - end, n)
            span["dropper_x"] = [round(float(x), 3) for x in pos]

    return edit


def _per_wire(doc: dict) -> None:
    """Table 2's contact-wire row read per wire (each wire carries the whole row)."""
    doc["contact"].update(EA=19.0e6, EI=279.0, mass_per_length=1.64, tension=24000.0)


def _scale_panto(key: str, index: int, factor: float) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        values = list(doc["pantograph"][key])
        values[index] = values[index] * factor
        doc["pantograph"][key] = values

    return edit


def variants() -> list[Variant]:
    """The one-at-a-time variants of issue 13: cheap ones (no new basis) first, then the
    others, those expected to matter most first (the order a cut-short run finishes in)."""
    v = [Variant("baseline", "baseline", "case as shipped", None, needs_basis=False)]
    v += [
        Variant("speed-0.95", "speed", "x0.95", None, needs_basis=False, speed_factor=0.95),
        Variant("speed-1.05", "speed", "x1.05", None, needs_basis=False, speed_factor=1.05),
    ]
    # No second published three-mass set can be cited with certainty (docs/assumptions.md);
    # the pantograph enters through these perturbations of the shipped set instead.
    for key, i, label, factors in (
        ("mass", 0, "head mass", (0.8, 1.2)),
        ("stiffness", 0, "head suspension k1", (0.8, 1.2)),
        ("damping", 2, "frame damping c3", (0.5, 2.0)),
    ):
        for f in factors:
            v.append(
                Variant(
                    f"panto-{key}{i + 1}-{f:g}", f"pantograph {label}", f"x{f:g}",
                    _scale_panto(key, i, f), needs_basis=False,
                )
            )  # fmt: skip
    v += [
        Variant("per-wire", "Table 2 contact row", "per wire (1.64 kg/m, EI 279, 24 kN)", _per_wire),  # noqa: E501
        Variant("support-0.1", "support stiffness", "x0.1", _scale_supports(0.1)),
        Variant("support-10", "support stiffness", "x10", _scale_supports(10.0)),
        Variant("sa-length-0.9", "steady-arm length", "0.9 m", _set("steady_arm", "length", 0.9)),
        Variant("sa-length-1.3", "steady-arm length", "1.3 m", _set("steady_arm", "length", 1.3)),
        Variant("sa-incl-5", "steady-arm inclination", "5 deg", _set("steady_arm", "inclination_deg", 5.0)),  # noqa: E501
        Variant("sa-incl-15", "steady-arm inclination", "15 deg", _set("steady_arm", "inclination_deg", 15.0)),  # noqa: E501
        Variant("system-height-1.2", "system height", "1.2 m", _system_height(1.2)),
        Variant("system-height-1.8", "system height", "1.8 m", _system_height(1.8)),
        Variant("presag-0", "presag", "0", _set("layout", "presag_ratio", 0.0)),
        Variant("presag-500", "presag", "span/500", _set("layout", "presag_ratio", 0.002)),
        Variant("tension-0.95", "wire tensions", "x0.95", _scale_tensions(0.95)),
        Variant("tension-1.05", "wire tensions", "x1.05", _scale_tensions(1.05)),
        Variant("twin-0.03", "twin spacing", "30 mm", _set("layout", "twin_spacing", 0.03)),
        Variant("twin-0.06", "twin spacing", "60 mm", _set("layout", "twin_spacing", 0.06)),
        Variant("dropper-ends-minus1", "dropper end distance", "-1 m", _dropper_ends(-1.0)),
        Variant("dropper-ends-plus1", "dropper end distance", "+1 m", _dropper_ends(1.0)),
        Variant("contact-EI-4", "Table 2 contact row", "pair, EI/4 = 69.75 N m2", _set("contact", "EI", 69.75)),  # noqa: E501
    ]  # fmt: skip
    return v


# --------------------------------------------------------------------------------------------
# TOML writing (the case documents are plain: scalars, lists, tables, one array of tables)
# --------------------------------------------------------------------------------------------


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v} to a case file")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to a case file")


def toml_text(doc: dict) -> str:
    """TOML text of a case document (inverse of ``tomllib.loads`` for these documents)."""
    lines = []
    tables, arrays = {}, {}
    for k, v in doc.items():
        if isinstance(v, dict):
            tables[k] = v
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays[k] = v
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, tab in tables.items():
        lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in tab.items()]
    for k, items in arrays.items():
        for tab in items:
            lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in tab.items()]
    return "\n".join(lines) + "\n"


def case_document(case_name: str) -> dict:
    """The TOML document of a built-in case name or a case file path."""
    if Path(case_name).is_file():
        return tomllib.loads(Path(case_name).read_text())
    text = resources.files("fem.cases").joinpath(f"{case_name}.toml").read_text()
    return tomllib.loads(text)


def write_variant_case(base_doc: dict, variant: Variant, folder: Path) -> Path:
    """Write the variant's case file (the baseline document edited) and return its path."""
    doc = copy.deepcopy(base_doc)
    doc["name"] = f"{base_doc['name']}-{variant.name}"
    if variant.edit is not None:
        variant.edit(doc)
    text = toml_text(doc)
    if tomllib.loads(text) != doc:  # the writer must round-trip
        raise RuntimeError(f"{variant.name}: TOML writer did not round-trip")
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{variant.name}.toml"
    if not path.exists() or path.read_text() != text:  # keep the file (and the basis) stable
        path.write_text(text)
    return path


# --------------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------------


@dataclass
class Setup:
    """A case form-found with its modal basis."""

    case: object
    model: object
    design: object
    nominal: object
    basis: object
    basis_seconds: float


def build_setup(
    case_path: str,
    comm,
    mode_request: dict,
    cache_dir: str | None,
    basis=None,
    element_size: float | None = None,
):
    """Load, discretise (``element_size`` m, default the case's), form-find and (unless
    ``basis`` is given) get the modal basis."""
    from fem.case import load_case
    from fem.modal_basis import compute_modal_basis
    from fem.model import discretize
    from fem.static import form_find, solve_static

    case = load_case(case_path)
    model = discretize(case, element_size)
    design = form_find(model, comm)
    nominal = solve_static(model, design, None, comm)
    t0 = time.perf_counter()
    if basis is None:
        basis = compute_modal_basis(model, nominal, comm, cache_dir=cache_dir, **mode_request)
    return Setup(case, model, design, nominal, basis, time.perf_counter() - t0)


def same_fe_model(a, b) -> bool:
    """True when two cases differ at most in name, source, pantograph and speed: the FE model
    (mass, stiffness, geometry) and therefore the modal basis are the same."""
    keep = dict(name=a.name, source=a.source, pantograph=a.pantograph)
    sim = replace(b.simulation, speed_kmh=a.simulation.speed_kmh)
    return replace(b, simulation=sim, **keep) == a


def run_geometries(
    setup: Setup, comm, seeds: int, speed_kmh: float | None, static_correction: bool = True
) -> list[dict]:
    """Statistics of the as-designed and as-built runs of one setup (one dict per geometry).

    ``static_correction=False`` runs without the residual flexibility of the truncated modes
    (``fem.dynamics.simulate``), whose set-up is computed once per model and dominated the
    cost of a variant on the loaded machine (minutes per variant)."""
    from fem.dynamics import simulate
    from fem.run_settings import RunSettings
    from fem.static import solve_static

    rows = []
    settings = RunSettings(speed_kmh=speed_kmh, static_correction=static_correction)
    geometries = [("designed", 0, None)] + [(d, s, d) for d in DRAWS for s in range(1, seeds + 1)]
    for label, seed, draw in geometries:
        if draw is None:
            static = setup.nominal
        else:
            dev = as_built_deviations(setup.case, seed, draw)
            static = solve_static(setup.model, setup.design, dev, comm)
        ds = simulate(setup.model, static, setup.basis, settings, basis_static=setup.nominal)
        row = {"geometry": label, "seed": seed}
        for var, short, scale in STATS:
            row[short] = scale * float(ds[var])
        rows.append(row)
    return rows


# --------------------------------------------------------------------------------------------
# Results file and table
# --------------------------------------------------------------------------------------------

FIELDS = (
    "variant", "group", "value", "element_size", "modes", "f_max_hz", "geometry", "seed",
    *(s for _, s, _ in STATS),
)  # fmt: skip


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as fh:
        out = []
        for r in csv.DictReader(fh):
            r["element_size"] = float(r["element_size"])
            for k in FIELDS[6:]:
                r[k] = float(r[k]) if k != "geometry" else r[k]
            r["seed"] = int(r["seed"])
            r["modes"] = int(r["modes"])
            r["f_max_hz"] = float(r["f_max_hz"])
            out.append(r)
        return out


def write_rows(path: Path, rows: list[dict]) -> None:
    """Write all rows atomically (temporary file + rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]) for k in FIELDS})
    os.replace(tmp, path)


def summarise(rows: list[dict], variant: str) -> dict:
    """Per geometry class: the as-designed row, and per draw the seed-mean of each statistic,
    the seed range of the std and the per-seed stds."""
    mine = [r for r in rows if r["variant"] == variant]
    out = {"designed": next(r for r in mine if r["geometry"] == "designed")}
    for d in DRAWS:
        rs = sorted((r for r in mine if r["geometry"] == d), key=lambda r: r["seed"])
        out[d] = {s: float(np.mean([r[s] for r in rs])) for _, s, _ in STATS}
        out[d]["std_range"] = float(np.ptp([r["std"] for r in rs]))
        out[d]["stds"] = [r["std"] for r in rs]
    return out


def table(rows: list[dict]) -> str:
    """The printed (markdown) table: value -> statistics, with changes against the baseline."""
    names = list(dict.fromkeys(r["variant"] for r in rows))
    if "baseline" not in names:
        return "(no baseline row yet)"
    base = summarise(rows, "baseline")
    r0 = next(r for r in rows if r["variant"] == "baseline")
    head = (
        f"element size {r0['element_size']:g} m; modes: {int(r0['modes'])} in the baseline "
        f"basis, up to {r0['f_max_hz']:.1f} Hz. "
        f"As designed: mean / std / max / min (N), contact loss (%), max steady-arm uplift (mm); "
        f"as built: seed-mean over the seeds of the std (N) and its change against the baseline "
        f"(per-seed stds in brackets). * = change of the std beyond {DESIGN_THRESHOLD_N:g} N "
        f"(as designed) or beyond the baseline's seed range (as built: independent "
        f"{base['independent']['std_range']:.1f} N, paired {base['paired']['std_range']:.1f} N)."
    )
    lines = [
        head,
        "",
        "| assumption | value | modes | designed mean / std / max / min | loss % | uplift mm "
        "| d std designed | built indep. std (seeds) | d std | built paired std (seeds) | d std |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in names:
        s = summarise(rows, name)
        r = next(x for x in rows if x["variant"] == name)
        d = s["designed"]
        dd = d["std"] - base["designed"]["std"]
        mark = "*" if abs(dd) > DESIGN_THRESHOLD_N else ""
        cells = [
            r["group"], r["value"], f"{int(r['modes'])} ({r['f_max_hz']:.0f} Hz)",
            f"{d['mean']:.1f} / {d['std']:.1f} / {d['max']:.1f} / {d['min']:.1f}",
            f"{d['loss%']:.2f}", f"{d['uplift']:.1f}", f"{dd:+.1f}{mark}",
        ]  # fmt: skip
        for draw in DRAWS:
            b = s[draw]
            delta = b["std"] - base[draw]["std"]
            sig = "*" if abs(delta) > base[draw]["std_range"] else ""
            seeds = "/".join(f"{x:.1f}" for x in b["stds"])
            cells += [f"{b['std']:.1f} ({seeds})", f"{delta:+.1f}{sig}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------------


def mode_request(args) -> dict:
    return {"n_modes": args.n_modes, "f_max": args.f_max}


def mode_tag(req: dict) -> str:
    return "-".join(
        t for t in (
            f"n{req['n_modes']}" if req["n_modes"] else "",
            f"f{req['f_max']:g}" if req["f_max"] else "",
        ) if t
    )  # fmt: skip


def finish_rows(variant: Variant, setup: Setup, rows: list[dict]) -> list[dict]:
    """Label the rows of a variant with its name, value and basis."""
    b = setup.basis
    for r in rows:
        r.update(
            variant=variant.name, group=variant.group, value=variant.value,
            element_size=float(setup.model.element_size), modes=int(b.n_modes),
            f_max_hz=float(b.frequency_hz[-1]),
        )  # fmt: skip
    return rows


def report(variant: Variant, setup: Setup, rows: list[dict], wall: float) -> None:
    new = [r for r in rows if r["variant"] == variant.name]
    print(
        f"{variant.name}: {setup.basis.n_modes} modes up to {setup.basis.frequency_hz[-1]:.1f} "
        f"Hz (basis {setup.basis_seconds:.0f} s), {wall:.0f} s; designed std {new[0]['std']:.2f} "
        f"N, built std " + " ".join(f"{r['std']:.1f}" for r in new[1:]),
        flush=True,
    )


def run_variant(
    variant: Variant, base_doc: dict, folder: Path, base: Setup | None, comm, args, req: dict
) -> tuple[Setup, list[dict], float]:
    """Form-find and run one variant; returns its setup, rows and wall time (s)."""
    t0 = time.perf_counter()
    path = write_variant_case(base_doc, variant, folder / "cases")
    if variant.needs_basis or base is None:
        setup = build_setup(str(path), comm, req, args.cache_dir, element_size=args.element_size)
    else:
        setup = build_setup(
            str(path), comm, req, args.cache_dir, basis=base.basis, element_size=args.element_size
        )
        if not same_fe_model(setup.case, base.case):
            raise RuntimeError(f"{variant.name}: changes the FE model but reuses the basis")
    speed = base_doc["simulation"]["speed_kmh"] * variant.speed_factor
    rows = finish_rows(
        variant, setup, run_geometries(setup, comm, args.seeds, speed, args.static_correction)
    )
    return setup, rows, time.perf_counter() - t0


def check_same_basis_model(setup: Setup, req: dict) -> None:
    """A basis read from a file must belong to this model: same stored rows, and its 20 lowest
    frequencies equal to a fresh solve's within 1e-6 (relative)."""
    from fem.modal_basis import compute_modal_basis

    b = setup.basis
    rows = np.asarray(setup.model.dynamic_dofs())
    if not np.array_equal(np.asarray(b.dof), rows):
        raise RuntimeError("--check-base-modes: the basis rows are not this model's")
    fresh = compute_modal_basis(setup.model, setup.nominal, MPI_SELF(), n_modes=20)
    err = np.max(np.abs(b.frequency_hz[:20] / fresh.frequency_hz - 1.0))
    if err > 1e-6:
        raise RuntimeError(f"--check-base-modes: frequencies differ by {err:.2g} (relative)")
    if b.n_modes > req["n_modes"]:
        setup.basis = b.truncated(req["n_modes"])
    print(f"  basis file matches this model: 20 lowest frequencies within {err:.1g}")


def MPI_SELF():  # noqa: N802
    from mpi4py import MPI

    return MPI.COMM_SELF


def check_truncation(args, base_doc: dict, folder: Path, comm, rows: list[dict]) -> None:
    """Baseline and one variant with ``--check-n-modes``: how much the differences move."""
    from fem.modal_basis import load_basis

    by_name = {v.name: v for v in variants()}
    variant = by_name[args.check_variant]
    req = {"n_modes": args.check_n_modes, "f_max": None}
    base_path = write_variant_case(base_doc, by_name["baseline"], folder / "cases")
    big = {}
    for v in (by_name["baseline"], variant):
        t0 = time.perf_counter()
        if v.name == "baseline" and args.check_base_modes:
            basis = load_basis(args.check_base_modes)
            s = build_setup(str(base_path), comm, req, None, basis=basis)
            check_same_basis_model(s, req)
            print(f"baseline basis from {args.check_base_modes} ({s.basis.n_modes} modes)")
        else:
            s = build_setup(
                str(write_variant_case(base_doc, v, folder / "cases")), comm, req, args.cache_dir
            )
        speed = base_doc["simulation"]["speed_kmh"] * v.speed_factor
        big[v.name] = run_geometries(s, comm, args.seeds, speed, args.static_correction)
        print(
            f"{v.name}: {s.basis.n_modes} modes up to {s.basis.frequency_hz[-1]:.1f} Hz, "
            f"{time.perf_counter() - t0:.0f} s"
        )
        del s
    small = {n: [r for r in rows if r["variant"] == n] for n in ("baseline", variant.name)}
    print(
        f"\ntruncation check, {variant.name}: difference variant - baseline of each statistic "
        f"with the sweep's basis ({int(small['baseline'][0]['modes'])} modes) and with "
        f"{args.check_n_modes} modes, per geometry"
    )
    print(f"{'geometry':<14} " + " ".join(f"{s:>22}" for _, s, _ in STATS))
    worst = dict.fromkeys((s for _, s, _ in STATS), 0.0)
    for i, g in enumerate(big["baseline"]):
        cells = []
        for _, s, _ in STATS:
            d_small = small[variant.name][i][s] - small["baseline"][i][s]
            d_big = big[variant.name][i][s] - big["baseline"][i][s]
            worst[s] = max(worst[s], abs(d_small - d_big))
            cells.append(f"{d_small:+9.2f} / {d_big:+9.2f}")
        print(f"{g['geometry'] + ' ' + str(g['seed']):<14} " + " ".join(f"{c:>22}" for c in cells))
    print("max |difference at sweep modes - difference at check modes|: " + ", ".join(
        f"{s} {v:.2f}" for s, v in worst.items()
    ))  # fmt: skip
    print("absolute values at the check modes (baseline, std): " + ", ".join(
        f"{g['geometry']} {g['seed']}: {g['std']:.1f}" for g in big["baseline"]
    ))  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="ca220", help="built-in case name or case file")
    ap.add_argument("--n-modes", type=int, default=None, help="modes per basis")
    ap.add_argument("--f-max", type=float, default=None, help="Hz, modes below this")
    ap.add_argument(
        "--element-size", type=float, default=None, help="m, beam elements (default: the case's)"
    )
    ap.add_argument(
        "--no-static-correction", dest="static_correction", action="store_false",
        help="simulate without the truncated modes' residual flexibility (faster set-up)",
    )  # fmt: skip
    ap.add_argument("--seeds", type=int, default=3, help="as-built seeds 1..N per draw")
    ap.add_argument("--only", nargs="+", default=None, help="variant names (baseline always)")
    ap.add_argument("--list", action="store_true", help="list the variants and exit")
    ap.add_argument("--out-dir", default="out/assumptions")
    ap.add_argument("--cache-dir", default=None, help="modal basis cache (default: the CLI's)")
    ap.add_argument("--check-variant", default=None, help="truncation check of this variant")
    ap.add_argument("--check-n-modes", type=int, default=12000)
    ap.add_argument("--check-base-modes", default=None, help="baseline basis file for the check")
    args = ap.parse_args(argv)
    all_variants = variants()
    if args.list:
        for v in all_variants:
            print(f"{v.name:<24} {v.group:<28} {v.value:<38} basis: {v.needs_basis}")
        return
    if args.n_modes is None and args.f_max is None:
        ap.error("give --n-modes N or --f-max HZ (the basis of every variant)")
    known = {v.name for v in all_variants}
    for n in args.only or []:
        if n not in known:
            ap.error(f"--only: unknown variant {n!r}; known: {', '.join(sorted(known))}")
    if args.check_variant is not None and args.check_variant not in known - {"baseline"}:
        ap.error(f"--check-variant: unknown variant {args.check_variant!r}")
    args.cache_dir = args.cache_dir or os.environ.get(
        "CATENARY_CACHE_DIR", str(Path.home() / ".cache" / "catenary")
    )
    print("command: " + shlex.join([sys.executable, *sys.argv]), flush=True)
    from mpi4py import MPI

    comm = MPI.COMM_SELF
    t_start = time.perf_counter()
    req = mode_request(args)
    folder = Path(args.out_dir)
    h_tag = "" if args.element_size is None else f"-h{args.element_size:g}"
    h_tag += "" if args.static_correction else "-nosc"
    csv_path = folder / f"assumptions-{Path(args.case).stem}{h_tag}-{mode_tag(req)}.csv"
    base_doc = case_document(args.case)
    rows = read_rows(csv_path)
    done = {r["variant"] for r in rows}
    if args.check_variant is not None:
        missing = {"baseline", args.check_variant} - done
        if missing:
            sys.exit(f"--check-variant: run the sweep of {sorted(missing)} first ({csv_path})")
        check_truncation(args, base_doc, folder, comm, rows)
        return
    todo = [v for v in all_variants[1:] if args.only is None or v.name in args.only]
    base_path = write_variant_case(base_doc, all_variants[0], folder / "cases")
    base = build_setup(str(base_path), comm, req, args.cache_dir, element_size=args.element_size)
    if "baseline" not in done:
        rows += finish_rows(
            all_variants[0],
            base,
            run_geometries(base, comm, args.seeds, None, args.static_correction),
        )
        write_rows(csv_path, rows)
        report(all_variants[0], base, rows, time.perf_counter() - t_start)
    failed: list[tuple[Variant, str]] = []
    for v in todo:
        if v.name in done:
            print(f"{v.name}: in {csv_path}, skipped", flush=True)
            continue
        try:
            setup, new, wall = run_variant(v, base_doc, folder, base, comm, args, req)
        except ValueError as exc:  # e.g. form-finding: the design cannot be held by droppers
            failed.append((v, str(exc)))
            print(f"{v.name}: FAILED: {exc}", flush=True)
            continue
        rows += new
        write_rows(csv_path, rows)
        report(v, setup, rows, wall)
        del setup
    print("\n" + table(rows))
    for v, msg in failed:
        print(f"| {v.group} | {v.value} | no run: {msg} |")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(
        f"\nwall time {time.perf_counter() - t_start:.0f} s, peak RSS {rss:.0f} MiB -> {csv_path}"
    )


if __name__ == "__main__":
    main()
