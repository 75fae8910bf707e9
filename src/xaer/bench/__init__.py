"""Benchmarks that compare xaer with the peers it replaces, in the same run."""
