"""run: a benchmark matrix into rows: plugin registry and specs, config and suites, scene sources, the runner, Dask."""
