"""Bridges to other reinforcement-learning libraries.

``xaer.integrations.sb3``: xaer's explanation-aware buffer as a Stable-Baselines3 replay buffer
and DQN/SAC/TD3 that weight their TD losses and update priorities (``pip install "xaer[sb3]"``).
Submodules are imported on demand, so ``xaer`` itself never needs the other library.
"""
