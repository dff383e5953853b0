"""The disc-thread model: kinematics and dynamics, equilibria, operating-point tables, switching."""
