"""The hand-object contact problem: hands, objects, data, training, refinement, metrics."""

import backbones._openmp  # noqa: F401  (first: sets OpenMP's idle spin before anything loads torch)
