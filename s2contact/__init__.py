"""The hand-object contact problem: hands, objects, data, training, refinement, metrics."""
