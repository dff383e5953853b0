"""Input signals of a scenario: pressure profiles and contact-force envelopes.

Every profile is a small immutable object, vectorised over time and in SI units
(pressures in Pa), with the ``breakpoints`` where it is not smooth so that an ODE
solver can stop there instead of stepping over a kink.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def smootherstep(x):
    """Quintic ramp 0 -> 1 on [0, 1] with zero first and second derivatives at the ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


@dataclass(frozen=True)
class Table:
    """Pressure through knots (times (K,) s, values (K,) Pa), held outside them.

    ``interpolation``: ``linear`` (piecewise linear), ``smooth`` (a smootherstep between
    neighbouring knots: plateaus at the knots, C2, the "manual" inflation of a lab),
    or ``steps`` (each value holds from its time until the next).
    """

    times: tuple
    values: tuple
    interpolation: str = "linear"

    def __call__(self, t):
        """Evaluate the profile at the times t (array_like), same shape."""
        t = np.asarray(t, dtype=float)
        ts, vs = np.asarray(self.times), np.asarray(self.values)
        if self.interpolation == "steps":
            idx = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1)
            return vs[idx]
        if self.interpolation == "linear" or len(ts) == 1:
            return np.interp(t, ts, vs)
        i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
        x = (t - ts[i]) / (ts[i + 1] - ts[i])
        return vs[i] + (vs[i + 1] - vs[i]) * smootherstep(x)

    @property
    def breakpoints(self) -> tuple:
        """Times (s) where the profile is not smooth (for the integrator)."""
        return tuple(self.times) if self.interpolation != "smooth" else ()


@dataclass(frozen=True)
class Sine:
    """P(t) = mean + amplitude sin(2 pi frequency t + phase), Pa."""

    mean: float
    amplitude: float
    frequency: float
    phase: float = 0.0

    def __call__(self, t):
        """Evaluate the profile at the times t (array_like), same shape."""
        t = np.asarray(t, dtype=float)
        return self.mean + self.amplitude * np.sin(2 * np.pi * self.frequency * t + self.phase)

    @property
    def breakpoints(self) -> tuple:
        """Times (s) where the profile is not smooth (for the integrator)."""
        return ()


@dataclass(frozen=True)
class Envelope:
    """Contact envelope, from 0 to 1 and back.

    0 before ``start``, a smootherstep up to 1 over ``ramp`` s, 1 until ``end``, a
    smootherstep down to 0 over ``ramp`` s after it.
    """

    start: float
    end: float
    ramp: float = 0.0

    def __call__(self, t):
        """Evaluate the profile at the times t (array_like), same shape."""
        t = np.asarray(t, dtype=float)
        if self.ramp <= 0.0:
            return ((t >= self.start) & (t < self.end)).astype(float)
        up = smootherstep((t - self.start) / self.ramp)
        down = 1.0 - smootherstep((t - self.end) / self.ramp)
        return up * down

    @property
    def breakpoints(self) -> tuple:
        """Times (s) where the profile is not smooth (for the integrator)."""
        if self.ramp <= 0.0:
            return (self.start, self.end)
        return (self.start, self.start + self.ramp, self.end, self.end + self.ramp)


@dataclass(frozen=True)
class PointForce:
    """A world-frame force (3,) N at a point fixed on a disc (0-based index, local (3,) m)."""

    disc: int
    local: tuple
    force: tuple
    envelope: Envelope

    def __call__(self, t):
        """Force at time(s) t: (3,) for a scalar t, (T, 3) for an array."""
        s = self.envelope(t)
        return np.multiply.outer(s, np.asarray(self.force, dtype=float))
