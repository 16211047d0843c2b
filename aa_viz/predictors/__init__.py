"""Acceleration predictors of a driving style: IDM and Gipps (classical, calibrated per style) and
the paper's per-style DNN regressor (Sec. III-B), each mapping a car-following state to m/s^2.

Also their fitting, saving and loading per run folder, their use as closed-loop controllers, their
evaluation (open loop as in Table II, closed loop, cross-style) and synthetic IDM traces."""
