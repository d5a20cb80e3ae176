"""Speed benchmarks: wall time, memory and scaling of the solver pieces (see README.md here)."""
