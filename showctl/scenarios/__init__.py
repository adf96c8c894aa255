"""Scenario generators: shows built in code for experiments, benchmarks and tests."""
