"""MPI entry point: rank 0 runs a Prefect flow, the other ranks evaluate its batches (BO
candidates, Jacobian columns) and join its collective steps (the modal basis's SLEPc solve:
:mod:`problem.collective`).

::

    mpirun -n 4 python -m flows.run_mpi --flow-run            # the flow run $PREFECT__FLOW_RUN_ID
    mpirun -n 4 python -m flows.run_mpi identify --params p.json   # a flow, no deployment

``--flow-run`` is what a deployment's job command uses (the Prefect worker sets
``PREFECT__FLOW_RUN_ID``); the sbatch template in ``deploy/slurm/`` wraps it in ``srun``. Worker
ranks never import Prefect. This module is the only one that touches ``COMM_WORLD``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

__all__ = ["main", "parse_args"]

FLOWS = {
    "identify": "flows.identify:identify_flow",
    "identify-line": "flows.identify_line:identify_line_flow",
    "simulate": "flows.simulate:simulate_flow",
    "synth": "flows.synth:synth_flow",
}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command line: ``--flow-run`` or ``FLOW [--params JSON|FILE]``."""
    p = argparse.ArgumentParser(prog="python -m flows.run_mpi", description=__doc__.split("\n")[0])
    p.add_argument("flow", nargs="?", choices=sorted(FLOWS), help="flow to run directly")
    p.add_argument("--params", default="{}", help="flow parameters: JSON text or a .json file")
    p.add_argument(
        "--flow-run",
        action="store_true",
        help="run the Prefect flow run named by $PREFECT__FLOW_RUN_ID (deployments)",
    )
    a = p.parse_args(argv)
    if a.flow_run == (a.flow is not None):
        p.error("give exactly one of FLOW or --flow-run")
    return a


def _params(text: str) -> dict:
    path = Path(text)
    if text.endswith(".json") and path.exists():
        text = path.read_text()
    params = json.loads(text)
    if not isinstance(params, dict):
        raise SystemExit(f"--params: must be a JSON object, got {type(params).__name__}")
    return params


def _root(args: argparse.Namespace) -> int:
    if args.flow_run:
        if not os.environ.get("PREFECT__FLOW_RUN_ID"):
            raise SystemExit("--flow-run: PREFECT__FLOW_RUN_ID is not set")
        import runpy

        sys.argv = [sys.argv[0]]  # prefect.engine takes the run id from argv[1] or the env
        try:
            runpy.run_module("prefect.engine", run_name="__main__", alter_sys=True)
        except SystemExit as e:
            return int(e.code or 0) if not isinstance(e.code, str) else 1
        return 0
    from inverse.mpi_evaluator import load_target

    fl = load_target(FLOWS[args.flow])
    state = fl(**_params(args.params), return_state=True)
    print(json.dumps({"flow": args.flow, "state": state.type.value}), flush=True)
    return 0 if state.is_completed() else 1


def main(argv: list[str] | None = None) -> int:
    """Run on every rank; returns the exit code of rank 0's flow (0 on worker ranks)."""
    args = parse_args(argv)
    from mpi4py import MPI

    from problem.collective import release_ranks, serve_ranks
    from problem.evaluator_ranks import evaluator_ranks

    comm = MPI.COMM_WORLD
    if comm.Get_rank() != 0:
        serve_ranks(comm)
        return 0
    code = 1
    with evaluator_ranks(comm, collective=True) as ranks:
        try:
            code = _root(args)
        finally:
            release_ranks(comm)
            if ranks.unresponsive:
                hung = sorted(ranks.unresponsive)
                print(f"run_mpi: ranks {hung} did not answer; aborting the job", flush=True)
                comm.Abort(1)
    return code


if __name__ == "__main__":
    sys.exit(main())
