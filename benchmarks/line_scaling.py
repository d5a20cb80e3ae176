"""The line flow over k small sections, 1 and 2 at once on this machine; the per-section cost
split (modal basis, identification, I/O); and the projection to a 100 km line on N Slurm jobs.

    python -m benchmarks.scaling --line                      # k = 2 sections, 1 and 2 at once
    python -m benchmarks.scaling --line --k 4 --concurrency 1 2 --max-iterations 2
    python -m benchmarks.scaling --line --processes          # sections at once as processes
    python -m benchmarks.line_scaling --project-only --basis-s 402   # the table alone

Each section is ``ca220-small`` with its own seeded as-built droppers (spans 3-4, 32
parameters), a force record and a survey at masts and mid-span (2 mm), identified by GN
(force + survey, one window, a small iteration budget) through :func:`problem.line.run.run_line`
(what ``catenary line`` runs; the Prefect flow ``identify-line`` runs the same orchestration
with subflows). Every section gets its own empty basis cache, as on a real line whose sections
all differ: its modal basis is solved cold (492 modes < 20 Hz). The cost of a section is split
into ``basis`` (the modal-basis solve), ``identification`` (the GN steps: simulations and
static solves) and ``io`` (the result file, its journal folder and the line dataset).

The projection takes a 100 km line of ``--sections`` sections of 22 spans (the full ``ca220``:
spans 8-18 identified, 209 parameters), one section per Slurm job at a time, on N jobs, from:
the measured simulations per parameter of the small sections (scaled by the parameter count,
209 / 32), the full case's measured cost of one full run (``--full-run-s``: 4.7 s per
candidate, 12 000 modes, one rank, docs/orchestration.md), of a restarted run
(``--restarted-run-s``: 2.1-2.7 s in the full-sector A4 run, docs/bayesian-optimisation.md) and
of a static solve (0.58 s, docs/performance.md), and the cold 12 000-mode basis (``--basis-s``:
402 s on one rank, docs/model.md; a newer measurement goes in here). With
``--ranks-per-job R`` the Jacobian batches are spread over R ranks at ``--efficiency``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent  # the children run from here (-m benchmarks.*)

SMALL_PARAMETERS = 32  # ca220-small, spans 3-4 droppers
FULL_PARAMETERS = 209  # ca220, spans 8-18 droppers + brackets at masts 8-18 (the paper's)


@dataclass
class SectionCost:
    """Measured cost of one section (s; counts of evaluations)."""

    name: str
    start: float = 0.0
    end: float = 0.0
    basis: float = 0.0
    identification: float = 0.0
    io: float = 0.0
    counts: dict = field(default_factory=dict)
    full_run_s: list = field(default_factory=list)
    restarted_run_s: list = field(default_factory=list)


class _TimedEvaluator:
    """Serial evaluator that times each request by kind (full run or restarted)."""

    def __init__(self, forward, cost: SectionCost):
        self.forward = forward
        self.cost = cost

    @property
    def n_workers(self) -> int:
        return 1

    def map(self, requests):
        out = []
        for r in requests:
            t0 = time.perf_counter()
            out.append(self.forward(r))
            dt = time.perf_counter() - t0
            if not r.static_only:
                (self.cost.full_run_s if r.restart_x is None else self.cost.restarted_run_s).append(
                    dt
                )
        return out


def timed_runner(costs: dict[str, SectionCost], t_origin: float):
    """A ``run_line`` section runner that records the cost split of every section."""

    def runner(name: str, spec: dict, config: dict, out: str) -> dict:
        from inverse.gn.run import GNRun
        from problem.basis import collective_basis
        from problem.gn import build_gn, gn_journal, gn_run_config, write_gn_result

        cost = costs.setdefault(name, SectionCost(name))
        cost.start = time.perf_counter() - t_origin
        spec = json.loads(json.dumps(spec))
        spec["forward"]["cache_dir"] = str(Path(out).parent / "basis-cache")  # cold, own basis
        t0 = time.perf_counter()
        basis = collective_basis(None, spec["forward"])
        cost.basis = time.perf_counter() - t0
        t0 = time.perf_counter()
        gn = build_gn(spec)
        cfg = gn_run_config(config)
        journal_dir, key = gn_journal(gn, cfg, out)
        run = GNRun(gn.problem, _TimedEvaluator(gn.forward_factory.build(), cost), cfg,
                    journal_dir, key)  # fmt: skip
        run.run()
        cost.identification = time.perf_counter() - t0
        t0 = time.perf_counter()
        result = run.result()
        write_gn_result(gn, result, cfg, key, out)
        cost.io = time.perf_counter() - t0
        cost.counts = result.counts.to_dict()
        cost.end = time.perf_counter() - t_origin
        return {"modes": basis["modes"], **cost.counts}

    return runner


def make_sections(work: Path, k: int, seed0: int = 11) -> list[tuple[str, Path, Path]]:
    """k seeded as-built ca220-small references with surveys (not timed)."""
    from catenary.cli import main

    out = []
    for i in range(k):
        name = f"s{i + 1:02d}"
        ref = work / "records" / f"{name}.nc"
        if not ref.exists():
            ref.parent.mkdir(parents=True, exist_ok=True)
            argv = ["synth", "ca220-small", "--seed", str(seed0 + i), "--dropper-spans", "3:4"]
            argv += ["--survey", "masts+midspan", "--survey-std", "2e-3", "--f-max", "20"]
            argv += ["--cache-dir", str(work / "synth-cache"), "--out", str(ref)]
            assert main(argv) == 0
        out.append((name, ref, ref.with_name(f"{name}.survey.csv")))
    return out


def write_manifest(path: Path, sections, max_iterations: int) -> None:
    gn = f"{{gn = {{max_iterations = {max_iterations}, max_swap_rounds = 0}}}}"
    text = '[line]\nname = "scaling"\noverlap_spans = 0\n'
    for name, ref, survey in sections:
        text += (
            f'[[section]]\nname = "{name}"\ncase = "ca220-small"\nrecords = ["{ref}"]\n'
            f'survey = "{survey}"\nalgorithm = "GN"\nconfig = {gn}\n'
        )
    path.write_text(text)


def _run_manifest(manifest: Path, out: Path, concurrency: int) -> tuple[list, float, float]:
    from problem.line.run import run_line

    costs: dict[str, SectionCost] = {}
    t0 = time.perf_counter()
    res = run_line(manifest, out, timed_runner(costs, t0), max_concurrent=concurrency,
                   forward_options={"f_max": 20.0})  # fmt: skip
    wall = time.perf_counter() - t0
    failed = {k: v for k, v in res.status.items() if v != "finished"}
    if failed:
        raise SystemExit(f"sections failed: {failed}")
    return list(costs.values()), wall, wall - max(c.end for c in costs.values())


def measure(work: Path, sections, concurrency: int, max_iterations: int, processes: bool) -> dict:
    """Run the line of ``sections`` with ``concurrency`` sections at once (threads of one line
    run, or ``processes``: one line run per process over its share of the sections)."""
    import shutil
    import subprocess

    folder = work / f"run-{'p' if processes else 'c'}{concurrency}"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    if not processes:
        manifest = folder / "line.toml"
        write_manifest(manifest, sections, max_iterations)
        costs, wall, assembly = _run_manifest(manifest, folder / "line.nc", concurrency)
        return {"mode": "threads", "concurrency": concurrency, "wall": wall,
                "assembly": assembly, "costs": costs}  # fmt: skip
    procs = []
    t0 = time.perf_counter()
    for i in range(concurrency):
        share = sections[i::concurrency]
        manifest = folder / f"line-{i}.toml"
        write_manifest(manifest, share, max_iterations)
        cmd = [sys.executable, "-m", "benchmarks.line_scaling", "--child", str(manifest)]
        procs.append(subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True))
    costs, assembly = [], 0.0
    for pr in procs:
        out, _ = pr.communicate()
        if pr.returncode:
            raise SystemExit(f"child failed: {out}")
        d = json.loads(out.strip().splitlines()[-1])
        costs += [SectionCost(**c) for c in d["costs"]]
        assembly = max(assembly, d["assembly"])
    wall = time.perf_counter() - t0
    return {"mode": "processes", "concurrency": concurrency, "wall": wall,
            "assembly": assembly, "costs": costs}  # fmt: skip


def child(manifest: Path) -> None:
    """One line run of a process (``--processes``): prints its costs as JSON."""
    from dataclasses import asdict

    costs, wall, assembly = _run_manifest(manifest, manifest.with_suffix(".nc"), 1)
    print(json.dumps({"costs": [asdict(c) for c in costs], "wall": wall, "assembly": assembly}))


def restart_fraction(case_name: str, margin: float = 5.0) -> float:
    """Mean share of a full run that a restarted Jacobian column simulates: from
    ``x_param - margin`` to the end of the run, averaged over the identified droppers."""
    import numpy as np

    from fem.case import load_case
    from fem.time_grid import time_grid
    from problem.identification import identification_layout

    case = load_case(case_name)
    layout = identification_layout(case, "A4", None)
    tg = time_grid(case)
    x0, x1 = tg.x_start, tg.x_end
    xs = np.array([p.x for p in layout.parameters], dtype=float)
    return float(np.mean(np.clip((x1 - (xs - margin)) / (x1 - x0), 0.0, 1.0)))


def _mean(v) -> float:
    return sum(v) / len(v) if v else float("nan")


def print_measured(rows: list[dict]) -> dict:
    """Print the measured table; returns the small case's per-section figures."""
    print("\nMeasured: line of k ca220-small sections (GN force + survey, own cold basis each)")
    print("| at once | how | sections | wall (s) | sections/h | basis (s) | identification (s) | "
          "io (s) | line assembly (s) | simulations | static solves | full run (s) | "
          "restarted (s) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        c = r["costs"]
        sims = _mean([x.counts["simulations"] for x in c])
        stat = _mean([x.counts["static_solves"] for x in c])
        print(
            f"| {r['concurrency']} | {r['mode']} | {len(c)} | {r['wall']:.1f} | "
            f"{3600 * len(c) / r['wall']:.1f} "
            f"| {_mean([x.basis for x in c]):.1f} | {_mean([x.identification for x in c]):.1f} | "
            f"{_mean([x.io for x in c]):.2f} | {r['assembly']:.2f} | {sims:.0f} | {stat:.0f} | "
            f"{_mean([t for x in c for t in x.full_run_s]):.3f} | "
            f"{_mean([t for x in c for t in x.restarted_run_s]):.3f} |"
        )
    one = rows[0]["costs"]
    return {
        "full_runs": _mean([x.counts["full_runs"] for x in one]),
        "restarted_runs": _mean([x.counts["restarted_runs"] for x in one]),
        "static_solves": _mean([x.counts["static_solves"] for x in one]),
        "io": _mean([x.io for x in one]),
        "t_full": _mean([t for x in one for t in x.full_run_s]),
        "t_restarted": _mean([t for x in one for t in x.restarted_run_s]),
    }


def project(small: dict, args) -> None:
    """Print the 100 km projection from the small figures and the full-case costs."""
    scale = FULL_PARAMETERS / SMALL_PARAMETERS
    f_full = restart_fraction("ca220", args.restart_margin)
    f_small = restart_fraction("ca220-small", args.restart_margin)
    measured_ratio = small["t_restarted"] / small["t_full"]
    full_runs = small["full_runs"] * scale
    restarted = small["restarted_runs"] * scale
    static = small["static_solves"] * scale
    t_sim = full_runs * args.full_run_s + restarted * args.restarted_run_s
    t_ident = t_sim + static * args.static_s
    t_sec = args.basis_s + t_ident + small["io"]
    r, eff = args.ranks_per_job, args.efficiency
    t_sec_r = args.basis_s + t_sim / (r * eff) + static * args.static_s + small["io"]
    from fem.case import load_case

    km = args.sections * float(load_case("ca220").mast_x[-1]) / 1000.0
    print(
        f"\nProjection: {args.sections} sections of 22 spans ({FULL_PARAMETERS} parameters each, "
        f"{km:.0f} km of ca220 sections end to end), one section per Slurm job at a time"
    )
    print(
        f"- simulations per section: {full_runs:.0f} full + {restarted:.0f} restarted "
        f"(+ {static:.0f} static solves) = the small section's counts x {scale:.2f} "
        f"({FULL_PARAMETERS} / {SMALL_PARAMETERS} parameters), same GN budget; each further "
        f"GN iteration adds {FULL_PARAMETERS} columns = "
        f"{FULL_PARAMETERS * args.restarted_run_s:.0f} s on one rank"
    )
    print(
        f"- full run {args.full_run_s:.1f} s, restarted column {args.restarted_run_s:.1f} s "
        f"(full ca220, docs/orchestration.md); the geometry alone would give {f_full:.2f} of "
        "a full run "
        f"(margin {args.restart_margin:g} m), but on ca220-small the measured ratio is "
        f"{measured_ratio:.2f} against {f_small:.2f} from the geometry (fixed per-run costs: "
        f"static solve, filter), so the measured full-case figure is used; static solve "
        f"{args.static_s:.2f} s"
    )
    print(
        f"- per section, 1 rank: basis {args.basis_s:.0f} s + identification {t_ident:.0f} s + "
        f"io {small['io']:.1f} s = {t_sec:.0f} s ({t_sec / 3600:.2f} h); with {r} ranks per job "
        f"(Jacobian batches at efficiency {eff:g}, basis and static solves on one rank): "
        f"{t_sec_r:.0f} s"
    )
    print(f"\n| Slurm jobs N | sections per job | wall, 1 rank/job (h) | of which bases (h) | "
          f"wall, {r} ranks/job (h) | core-hours (1 rank/job) |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for n in args.jobs:
        per_job = math.ceil(args.sections / n)
        wall, bases = per_job * t_sec / 3600, per_job * args.basis_s / 3600
        core_h = args.sections * t_sec / 3600
        print(
            f"| {n} | {per_job} | {wall:.2f} | {bases:.2f} | {per_job * t_sec_r / 3600:.2f} | "
            f"{core_h:.1f} |"
        )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="benchmarks/scaling.py --line", description=__doc__)
    p.add_argument("--k", type=int, default=2, help="sections of the measured line")
    p.add_argument("--concurrency", type=int, nargs="+", default=[1, 2], help="sections at once")
    p.add_argument("--max-iterations", type=int, default=2, help="GN budget per section")
    p.add_argument(
        "--processes",
        action="store_true",
        help="sections at once in separate processes (as Slurm jobs), not threads",
    )
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    p.add_argument("--work", default=str(ROOT / "out" / "line-scaling"), help="work folder")
    p.add_argument("--sections", type=int, default=80, help="projection: sections of the line")
    p.add_argument("--jobs", type=int, nargs="+", default=[1, 8, 32, 80], help="Slurm jobs N")
    p.add_argument("--basis-s", type=float, default=402.0,
                   help="s, cold 12 000-mode ca220 basis, one rank (docs/model.md)")  # fmt: skip
    p.add_argument("--full-run-s", type=float, default=4.7,
                   help="s, one full ca220 run, 12 000 modes (docs/orchestration.md)")  # fmt: skip
    p.add_argument("--restarted-run-s", type=float, default=2.4,
                   help="s, one restarted ca220 run (docs/bayesian-optimisation.md)")  # fmt: skip
    p.add_argument("--ranks-per-job", type=int, default=8, help="projection: ranks per job")
    p.add_argument("--efficiency", type=float, default=0.9, help="Jacobian batch efficiency")
    p.add_argument("--static-s", type=float, default=0.58,
                   help="s, one static solve of ca220 (docs/performance.md: 0.58 s)")  # fmt: skip
    p.add_argument("--restart-margin", type=float, default=5.0, help="m, GN's restart margin")
    p.add_argument("--project-only", action="store_true",
                   help="no measurement: project from --small JSON figures")  # fmt: skip
    p.add_argument("--small", default=None, help="JSON of the small figures (from a run)")
    args = p.parse_args(argv)
    if args.child:
        child(Path(args.child))
        return 0
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    if args.project_only:
        src = Path(args.small) if args.small else work / "small.json"
        small = json.loads(src.read_text())
    else:
        sections = make_sections(work, args.k)
        rows = [
            measure(work, sections, c, args.max_iterations, args.processes)
            for c in args.concurrency
        ]
        small = print_measured(rows)
        (work / "small.json").write_text(json.dumps(small, indent=1))
    project(small, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
