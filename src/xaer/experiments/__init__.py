"""Experiments: training runs, the paper's scoring protocol, tables and plots."""
