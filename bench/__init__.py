"""What researchers run: cost tables (`python -m bench.cost`), sweeps, tables and plots."""

import backbones._openmp  # noqa: F401  (first: sets OpenMP's idle spin before anything loads torch)
