"""Benchmarks of flexobs, run by ``make bench`` (``python -m benchmarks``)."""
