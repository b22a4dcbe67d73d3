"""Independent oracles (scipy / mpmath / plain numpy loops) for the tests and benchmarks.

Never imported by the rest of the package (tools/import_graph.py checks it)."""
