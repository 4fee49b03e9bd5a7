"""Benchmarks, one module per stage, each with ``run(quick: bool) -> dict`` of figures.

Benchmarks are not tests: they measure the real code path on generated data with known truth
and, where a peer exists, run it on the same work in the same process.
"""
