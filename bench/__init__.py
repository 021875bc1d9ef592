"""Benchmark scripts: they print tables (and write PNGs with the ``plots`` extra); not tests."""
