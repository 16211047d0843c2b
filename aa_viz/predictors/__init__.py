"""Acceleration predictors of one driving style: IDM and Gipps (classical, calibratable) and the
per-style DNN regressor of the paper (Sec. III-B); each maps a car-following state to m/s^2."""
