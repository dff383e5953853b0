"""Contact analysis of one estimate: detection, then isolation and identification.

The step between estimating and writing: ``analyse(model, est, cfg)`` finds the contact
intervals in the estimated torques (:mod:`softobs.contact.detect`) and identifies the
point force behind each (:mod:`softobs.contact.identify`). The results writer only
writes what it is given.
"""

from __future__ import annotations

from dataclasses import dataclass

from softobs.contact.detect import Interval, detect
from softobs.contact.identify import ContactEstimate, identify

__all__ = ["ContactAnalysis", "analyse"]


@dataclass(frozen=True)
class ContactAnalysis:
    """What the contact analysis found in one estimate.

    Attributes
    ----------
    intervals : tuple of Interval
        The detected contact intervals, in time order.
    level : dict
        The detection threshold and how it was set (``summary.json``'s
        ``contact_detection``).
    identified : tuple of ContactEstimate
        One identified point force per interval, same order.
    """

    intervals: tuple[Interval, ...]
    level: dict
    identified: tuple[ContactEstimate, ...]


def analyse(model, est, cfg) -> ContactAnalysis:
    """Detect the contact intervals of an estimate and identify each contact.

    Parameters
    ----------
    model : softobs.model.dynamics.Model
        The robot.
    est : softobs.observe.observer.Estimate
        The estimate (its ``time`` (T,) and ``tau`` (T, n) are searched).
    cfg : softobs.config.parse.ObserverConfig
        Its ``contact_*`` settings drive the detection.

    Returns
    -------
    ContactAnalysis
    """
    intervals, level = detect(est.time, est.tau, threshold=cfg.contact_threshold,
                              factor=cfg.contact_factor, release=cfg.contact_release,
                              min_duration=cfg.contact_min_duration, skip=cfg.contact_skip)
    identified = identify(model, est, intervals) if intervals else []
    return ContactAnalysis(tuple(intervals), level, tuple(identified))
