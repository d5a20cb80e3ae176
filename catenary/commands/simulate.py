"""``catenary simulate``: the pantograph-catenary interaction of one geometry -> run.nc."""

from __future__ import annotations

from catenary.commands.arguments import SPEED_RANGE, ranged
from catenary.commands.common import add_case, add_modes, forward_spec, world
from inverse.io import write_dataset_atomic
from problem.runs import simulate_geometry
from problem.setup import build_setup


def add_parser(sub) -> None:
    s = sub.add_parser("simulate", help="pantograph-catenary dynamic interaction")
    add_case(s)
    s.add_argument("--geometry", help="geometry deviations (.nc or .toml, m)")
    s.add_argument(
        "--speed", type=ranged(SPEED_RANGE, "km/h"), default=None, help="km/h (default: case)"
    )
    add_modes(s)
    s.add_argument("--out", required=True, help="output netCDF file")
    s.set_defaults(func=run)


def print_run_summary(ds, out: str) -> None:
    """One line: modes, times and the sector statistics of a run."""
    a = ds.attrs
    print(
        f"{a.get('case', '')}: {a['n_modes']} modes, {a['simulated_time_s']:.2f} s simulated in "
        f"{a['wall_time_s']:.2f} s; analysis sector: mean {float(ds.mean_contact_force):.1f} N, "
        f"std {float(ds.std_contact_force):.1f} N, max {float(ds.max_contact_force):.1f} N, "
        f"min {float(ds.min_contact_force):.1f} N, contact loss "
        f"{float(ds.contact_loss_percent):.2f} %, max steady-arm uplift "
        f"{1e3 * float(ds.max_uplift_steady_arm):.1f} mm -> {out}"
    )


def run(args) -> int:
    comm = world()
    setup = build_setup(forward_spec(args), comm)
    ds = simulate_geometry(setup, setup.geometry(args.geometry), comm, speed_kmh=args.speed)
    if ds is None:
        return 0
    write_dataset_atomic(ds, args.out)
    print_run_summary(ds, args.out)
    return 0
