"""softobs: states and contact torques of a fabric-reinforced inflatable soft robot.

The disc-thread model (MODEL.md 1-4), operating-point tables for the switched LPV
system (MODEL.md 5) and the switched third-order sliding-mode observer (MODEL.md 6)
of Bui & Schultz, with the fixes softobs documents in ``docs/``.
"""

__version__ = "0.1.0"
