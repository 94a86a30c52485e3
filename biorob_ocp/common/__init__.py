"""The plumbing every stage shares: the validated configs, errors and exit codes, names, files
written whole, compiled CasADi code, the C allocator's settings, Ctrl-C, progress, Dask clusters."""
