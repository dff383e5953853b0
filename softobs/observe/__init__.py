"""Estimation: the marker measurement, the switched sliding-mode observer, tuning, baselines."""
