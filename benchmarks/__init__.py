"""The project's benchmarks (not installed with the package): run them from the repository root.

``python -m benchmarks`` (``make bench``) runs the default set and writes ``BENCHMARKS.md``;
``python -m benchmarks NAME`` runs one; ``python -m benchmarks --list`` lists them
(:mod:`benchmarks.registry`). Records go to ``benchmarks/records/NAME.json``
(:mod:`benchmarks.output`).
"""
