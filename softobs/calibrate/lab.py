"""A "lab robot": the nominal robot perturbed the way a real one differs from its config.

Used to make the shipped calibration example, the benchmark's unseen robots and the
tests' synthetic cases. Geometry and masses stay as given (measured with a ruler and a
scale); every wall spring's stiffness is scaled by a factor within +-``springs``, every
joint stiffness within +-``joint``, every damper within +-``damping``, every rest-pose
angle moves by up to +-``rest`` rad, and ``n_markers`` markers are glued ``marker_deg``
degrees (either way) from the rim angle the config gives.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from softobs.config.parse import MarkerSpec, RobotConfig

__all__ = ["perturb_robot"]


def perturb_robot(rcfg: RobotConfig, rng, *, springs: float = 0.25, joint: float = 0.40,
                  damping: float = 0.30, rest: float = 0.02, marker_deg: float = 3.0,
                  n_markers: int = 2, name: str | None = None) -> RobotConfig:
    """Draw a perturbed robot (uniform factors and offsets).

    Parameters
    ----------
    rcfg : RobotConfig
        The nominal robot.
    rng : numpy.random.Generator
        The only source of randomness.
    springs, joint, damping : float
        Relative half-widths for wall-spring stiffness, joint stiffness and every
        damper (spring dampers, joint dampers, mass damping).
    rest : float
        Half-width of the rest-pose offsets, rad.
    marker_deg : float
        Rim-angle error of the displaced markers, degrees (sign drawn at random).
    n_markers : int
        How many markers (not on the root disc) are displaced.
    name : str, optional
        Name of the new robot.

    Returns
    -------
    RobotConfig
        With springs per pair and markers by position.
    """
    def factor(width, size):
        return 1.0 + width * rng.uniform(-1.0, 1.0, size)

    pairs = []
    for pair in rcfg.springs:
        fk, fc = factor(springs, len(pair)), factor(damping, len(pair))
        pairs.append(tuple(dataclasses.replace(s, stiffness=s.stiffness * a,
                                               damping=s.damping * b)
                           for s, a, b in zip(pair, fk, fc, strict=True)))
    n = rcfg.n_coords
    kq = np.asarray(rcfg.joint_stiffness) * factor(joint, n)
    jd = np.asarray(rcfg.joint_damping) * factor(damping, n)
    cm = rcfg.mass_damping * float(factor(damping, 1)[0])
    q_rest = np.asarray(rcfg.rest) + rest * rng.uniform(-1.0, 1.0, n)
    movable = [i for i, m in enumerate(rcfg.markers) if m.disc > 1]
    chosen = sorted(rng.choice(movable, size=min(n_markers, len(movable)), replace=False))
    signs = rng.choice([-1.0, 1.0], size=len(chosen))
    markers = list(rcfg.markers)
    for i, sign in zip(chosen, signs, strict=True):
        m = markers[i]
        r = rcfg.discs[m.disc - 1].radius
        x, y, h = m.position
        theta = math.atan2(x, r - y) + math.radians(sign * marker_deg)
        markers[i] = MarkerSpec(m.name, m.disc, (r * math.sin(theta),
                                                 r * (1.0 - math.cos(theta)), h))
    return dataclasses.replace(
        rcfg, name=name or f"{rcfg.name}-lab", springs=tuple(pairs),
        joint_stiffness=tuple(float(x) for x in kq), joint_damping=tuple(float(x) for x in jd),
        mass_damping=cm, rest=tuple(float(x) for x in q_rest), markers=tuple(markers),
        text="")
