"""SAC-Lagrangian agents of the C-DRL framework (paper Sec. III-C, IV-D): networks, the normalised
Lagrange multiplier, the replay buffer, the agent's update, checkpoints and the training loop."""
