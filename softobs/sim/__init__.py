"""Ground truth: input profiles, the LPV and nonlinear simulators, and scenario files."""
