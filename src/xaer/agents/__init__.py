"""Off-policy agents (DQN, TD3, SAC) that learn from any xaer replay buffer."""
