"""store: the run directory on disk: where each file lives, the results.csv contract, and reading a run back."""
