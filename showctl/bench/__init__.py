"""Benchmarks: whole workloads timed in one process, reported as medians and percentiles."""
