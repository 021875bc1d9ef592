"""Benchmark scripts: they print tables (and write PNGs with the ``plots`` extra); not tests."""

from sinsbench.cli import single_threaded_blas

single_threaded_blas()  # before any benchmark imports numpy: its small matrices in one BLAS thread
