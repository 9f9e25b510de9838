"""mintime tools: the ``mintime`` command line, log analysis and benchmarks."""
