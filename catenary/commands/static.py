"""``catenary static``: the static equilibrium of a case, as designed or as built."""

from __future__ import annotations

from catenary.commands.common import add_case, check_case, world
from common.version import software_version
from fem.model import discretize
from fem.static import form_find, solve_static
from fem.static_output import static_dataset
from inverse.io import write_dataset_atomic
from problem.parameters import layout_for, read_parameters, to_deviations
from problem.setup import init_petsc


def add_parser(sub) -> None:
    s = sub.add_parser("static", help="static equilibrium of a case (as-designed or as-built)")
    add_case(s)
    s.add_argument("--geometry", help="geometry deviations (.nc or .toml, m)")
    s.add_argument("--out", required=True, help="output netCDF file")
    s.set_defaults(func=run)


def run(args) -> int:
    case = check_case(args)
    comm = world()
    init_petsc(args.petsc_options, comm)
    model = discretize(case, args.element_size)
    design = form_find(model, comm)
    dev = None
    if args.geometry:
        layout = layout_for(case)
        dev = to_deviations(case, layout, read_parameters(args.geometry, layout))
    state = solve_static(model, design, dev, comm)
    if comm.rank == 0:
        ds = static_dataset(model, state, software_version=software_version())
        write_dataset_atomic(ds, args.out)
        sa = ds["steady_arm_height"].values
        print(
            f"{case.name}: {model.n_dof} DOFs, {model.mesh.n_droppers} droppers, "
            f"Newton {state.report.iterations} it; contact wire at steady arms "
            f"{sa[1:-1].min():.4f}..{sa[1:-1].max():.4f} m -> {args.out}"
        )
    return 0
