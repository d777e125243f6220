"""Benchmark harness for wipcas (``python -m benchmarks.run``); see benchmarks/run.py."""
