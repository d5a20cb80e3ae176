# Prefect 3 deployments of the catenary flows, all on the finite-element problem. Deploy from
# the repository root:
#   export CATENARY_ROOT=$PWD
#   prefect deploy --prefect-file deploy/prefect.yaml --all
# See deploy/README-deploy.md. Pools: catenary-local (process, workstation) and catenary-slurm
# (process pool whose job command submits an sbatch job; deploy/slurm/base-job-template.json).
# Every identify deployment takes `spec`, a problem spec (problem.spec.IdentificationSpec):
# the forward model (case, modes, cache) and the force record to identify against; override it
# per run, e.g.  prefect deployment run identify/identify-small --params '{"spec": {...}}'.
name: catenary-inverse
prefect-version: 3.9.4

build: null
push: null

# The worker runs the flow from the repository checkout (shared file system on a cluster).
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $CATENARY_ROOT }}"

definitions:
  small_forward: &small_forward
    case: ca220-small
    f_max: 20.0
  small_config: &small_config
    seed: 0
    bo: {n_calls: 4, batch_size: 2, n_initial_points: 2, n_points: 200, gp_restarts: 0,
         acq_func: EI}
    schedule: {max_inner: 1}
  small_spec: &small_spec
    forward: *small_forward
    observations: [{kind: force, path: out/deploy/reference-small.nc}]
    algorithm: A4
    spans: [3, 3]

deployments:
  # ca220-small on the workstation, one process: a smoke test of the whole chain (run
  # synth-small first, it writes the reference this one identifies).
  - name: identify-small
    entrypoint: flows/identify.py:identify_flow
    description: Identify span 3's dropper lengths of ca220-small (A4, small budget).
    parameters:
      spec: *small_spec
      config: *small_config
      out: out/deploy/identify-small.nc
      max_evaluations: 40
    work_pool:
      name: catenary-local
      job_variables: {}

  # Same flow on the workstation's cores: BO batches evaluated on 2 MPI ranks.
  - name: identify-mpi-local
    entrypoint: flows/identify.py:identify_flow
    description: Identification of ca220-small with the BO batches on 2 local MPI ranks.
    parameters:
      spec: *small_spec
      config: *small_config
      out: out/deploy/identify-mpi.nc
      batch_timeout: 3600
    work_pool:
      name: catenary-local
      job_variables:
        command: "mpirun -n 2 --oversubscribe python -m flows.run_mpi --flow-run"

  # Cluster: the full CA-220 section with 12 000 modes; the worker (login node) submits one
  # Slurm job per flow run; the job starts the ranks. Set spec.observations to your record.
  - name: identify-slurm
    entrypoint: flows/identify.py:identify_flow
    description: Identification of the full CA-220 sector as a Slurm batch job over ntasks ranks.
    parameters:
      spec:
        forward: {case: ca220, n_modes: 12000}
        observations: [{kind: force, path: data/reference.nc}]
        algorithm: A4
      out: out/deploy/identify-slurm.nc
      batch_timeout: 7200
    work_pool:
      name: catenary-slurm
      job_variables:
        ntasks: 8
        time_limit: "08:00:00"

  # Gauss-Newton on the workstation's cores: one task run per GN window, the Jacobian columns
  # of each iteration on 2 MPI ranks, the modal basis solved by both ranks (run synth-small
  # first; add {kind: survey, path: ...} to spec.observations for a survey).
  - name: identify-gn-mpi-local
    entrypoint: flows/identify.py:identify_flow
    description: Gauss-Newton on span 3 of ca220-small, Jacobian batches on 2 local MPI ranks.
    parameters:
      spec:
        forward: *small_forward
        observations: [{kind: force, path: out/deploy/reference-small.nc}]
        algorithm: GN
        spans: [3, 3]
      config: {gn: {max_iterations: 3}}
      out: out/deploy/identify-gn-mpi.nc
      batch_timeout: 3600
    work_pool:
      name: catenary-local
      job_variables:
        command: "mpirun -n 2 --oversubscribe python -m flows.run_mpi --flow-run"

  - name: synth-small
    entrypoint: flows/synth.py:synth_flow
    description: Synthetic as-built reference of ca220-small (span 3 droppers, seed 3).
    parameters:
      forward: *small_forward
      seed: 3
      dropper_spans: "3:3"
      out: out/deploy/reference-small.nc
    work_pool: {name: catenary-local, job_variables: {}}

  - name: simulate-small
    entrypoint: flows/simulate.py:simulate_flow
    description: Contact force of the design geometry of ca220-small.
    parameters: {forward: *small_forward, out: out/deploy/run-small.nc}
    work_pool: {name: catenary-local, job_variables: {}}

  # A line of sections (a TOML manifest, see problem/line/manifest.py): each section is a subflow run of
  # identify; rerunning skips the sections whose inputs match a finished result.
  - name: identify-line
    entrypoint: flows/identify_line.py:identify_line_flow
    description: Identify every section of a line manifest; one line dataset.
    parameters:
      manifest: data/line.toml
      out: out/deploy/line.nc
      max_concurrent: 1
      forward_options: {f_max: 60.0}
    work_pool: {name: catenary-local, job_variables: {}}

  # One section of a line as its own deployment run: identify-line with
  # section_deployment = "identify/identify-section" runs every section through it (the
  # parameters below are defaults; the line flow sends each section's spec, config and out).
  # Put it on the Slurm pool (and section_job_variables = {ntasks: 8}) for one job per section.
  - name: identify-section
    entrypoint: flows/identify.py:identify_flow
    description: One section of a line (identify-line's section_deployment).
    parameters:
      spec: *small_spec
      config: *small_config
      out: out/deploy/section.nc
    work_pool: {name: catenary-local, job_variables: {}}
