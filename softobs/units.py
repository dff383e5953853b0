"""Units softobs accepts at its edges; everything inside is SI (MODEL.md 3)."""

#: One psi in pascal, exactly: 1 lbf / in^2 = 0.45359237 kg x 9.80665 m/s^2 / (0.0254 m)^2
#: (FORMATS.md, MODEL.md 3).
PSI = 6894.757293168361

#: Pascal per unit, for every pressure unit softobs accepts.
PRESSURE_UNITS: dict[str, float] = {"psi": PSI, "kPa": 1.0e3, "Pa": 1.0}

#: Metre per unit, for marker positions.
LENGTH_UNITS: dict[str, float] = {"m": 1.0, "cm": 1.0e-2, "mm": 1.0e-3}
