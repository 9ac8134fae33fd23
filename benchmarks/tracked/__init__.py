"""Benchmarks tracked across commits with airspeed velocity (``asv.conf.json``).

Each module times one hot path of the flow with the library's public API, the same at every
commit since the tracking began (b3879fa), so that ``asv continuous A B`` compares like with
like. docs/results.md says how to run them.
"""
