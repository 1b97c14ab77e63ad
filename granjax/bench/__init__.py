"""Benchmark drivers behind `granjax bench` (scripts in benchmarks/ call these)."""
