"""Benchmark report: tables and figures from `flatlands evaluate` outputs."""
