"""Estimation: the human hand model, per-subject calibration, UKF tracking, grasp-instant extraction."""
