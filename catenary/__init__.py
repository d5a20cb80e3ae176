"""Command-line interface ``catenary``."""

import os

__version__ = "0.1.0"

# A process started without mpirun is an MPI singleton: OpenMPI 4 then forks an ``orted``
# daemon inside MPI_Init, 2.7 s of every serial command on this machine (0.27 s isolated).
# The setting applies to singletons only (ignored under mpirun/srun); the CLI needs no
# MPI_Comm_spawn, the one thing an isolated singleton cannot do. A user's own value wins.
os.environ.setdefault("OMPI_MCA_ess_singleton_isolated", "1")
