"""Prefect flows and tasks around :mod:`problem` (only rank 0 imports Prefect), and the two
commands a Prefect deployment's job runs: :mod:`flows.run_mpi` (the flow run on MPI ranks) and
:mod:`flows.slurm_submit` (the Slurm work pool's submission). Code without Prefect lives in
``problem`` (the line, the evaluator ranks, the collective calls, the progress line)."""
