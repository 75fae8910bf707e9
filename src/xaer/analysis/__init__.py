"""Runs read back: the paper's scoring protocol, statistics over seeds, Table I, learning
curves, label counts, summary folders, and ``xaer explain`` / ``xaer render``."""
