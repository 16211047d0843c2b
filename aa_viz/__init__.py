"""aa-viz: human-like, safe car-following from naturalistic driving data, made visible.

Reproduces and extends Selvaraj et al. (2024), "Adaptive Autopilot: Constrained DRL for Diverse
Driving Behaviors"."""

__version__ = "0.1.0"
