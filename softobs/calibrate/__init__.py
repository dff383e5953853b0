"""Calibration: fit the robot model to logs of the robot (softobs calibrate)."""
