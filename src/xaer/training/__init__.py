"""One training run: its config, the agent and buffer it builds, the loop, the logs and
checkpoints of its run folder, and ``xaer train`` / ``xaer evaluate``."""
