"""The C-DRL agents (paper Sec. III-C, IV-D): the car-following environment, SAC-Lagrangian and
its parts, training one agent or a run's agents side by side, and evaluating the trained agents.

env: the environment; networks, lagrange, buffer, sac: the agent; checkpoint: its files;
style_data, agent_folders: a style's traces, regressor and agent folders in a run; trainer: one
agent's training; pool: a run's agents trained in worker processes; agent_evaluation: the agents
on held-out traces and the whole evaluate step."""
