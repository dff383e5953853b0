"""Contact analysis of one estimate.

The step between estimating and writing: ``analyse(model, est, cfg)``. By default
(``contact.estimator: structured``) the offline contact estimator
(:mod:`softobs.contact.structured`) finds every contact (segmentation, point forces,
force time courses) and the structured torque that ``tau_*`` reports. With
``contact.estimator: none`` (``softobs estimate --contacts none``) the earlier analysis:
the contact intervals of the observer's torque (:mod:`softobs.contact.detect`) and one
identified point force per interval (:mod:`softobs.contact.identify`). The results
writer only writes what it is given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softobs.contact.detect import Interval, detect
from softobs.contact.identify import ContactEstimate, identify
from softobs.contact.structured import (
    Settings,
    StructuredEstimate,
    estimate_contacts,
)

__all__ = ["ContactAnalysis", "analyse", "reads_raw_torque"]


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
        One identified point force per interval, same order (empty with the
        structured estimator).
    structured : StructuredEstimate or None
        The structured estimate (tau (T, n), the contacts), or None with
        ``contact.estimator: none``.
    """

    intervals: tuple[Interval, ...]
    level: dict
    identified: tuple[ContactEstimate, ...]
    structured: StructuredEstimate | None = None


def reads_raw_torque(cfg, est) -> bool:
    """Tell whether :func:`analyse` reads the estimate's ``tau_raw`` (T, n).

    Not with the structured estimator on the nonlinear model when at least two samples
    have a measurement (its offline torque comes from q_m,
    :func:`softobs.contact.structured.offline_torque`); the others explain ``tau_raw``.

    Parameters
    ----------
    cfg : softobs.config.parse.ObserverConfig
    est : softobs.observe.observer.Estimate
        Its ``measured`` (T,) bool and ``q_meas`` (T, n).

    Returns
    -------
    bool
    """
    structured = getattr(cfg, "contact_estimator", "none") == "structured"
    if not (structured and cfg.model == "nonlinear"):
        return True
    ok = np.asarray(est.measured, dtype=bool) & np.all(np.isfinite(est.q_meas), axis=1)
    return int(np.count_nonzero(ok)) < 2


def analyse(model, est, cfg, record=None) -> ContactAnalysis:
    """Detect the contact intervals of an estimate and identify each contact.

    Parameters
    ----------
    model : softobs.model.dynamics.Model
        The robot.
    est : softobs.observe.observer.Estimate
        The estimate (its ``time`` (T,) and ``tau`` (T, n) are searched).
    cfg : softobs.config.parse.ObserverConfig
        Its ``contact_estimator`` chooses the analysis; with ``none`` its ``contact_*``
        settings drive the detection.
    record : tuple, optional
        :func:`softobs.contact.structured.offline_torque`'s (tau, valid), where
        :func:`reads_raw_torque` is False, given away (whitened in place); by default the
        analysis makes it from the estimate's ``q_meas``.

    Returns
    -------
    ContactAnalysis
    """
    if getattr(cfg, "contact_estimator", "none") == "structured":
        # the nonlinear model's zero-lag offline torque; for the LPV models (the
        # paper's) the observer's own per-sample torque is the record to explain
        # (converging from its initial estimate over the config's contact.skip)
        if cfg.model == "nonlinear":
            settings = Settings(skip=min(cfg.contact_skip, 0.3))
            if record is None:
                se = estimate_contacts(model, est, settings)
            else:
                se = estimate_contacts(model, est, settings, torque=record[0],
                                       valid=record[1], owned=True)
        else:
            # no allowance for model errors (rel_tol): the LPV torque of a point force
            # is not exact, and a noise-free log must pass the chi^2 test on its own
            se = estimate_contacts(model, est, Settings(skip=cfg.contact_skip, rel_tol=0.0),
                                   torque=est.tau_raw)
        return ContactAnalysis(tuple(se.intervals()), se.level, (), se)
    intervals, level = detect(est.time, est.tau, threshold=cfg.contact_threshold,
                              factor=cfg.contact_factor, release=cfg.contact_release,
                              min_duration=cfg.contact_min_duration, skip=cfg.contact_skip)
    identified = identify(model, est, intervals) if intervals else []
    return ContactAnalysis(tuple(intervals), level, tuple(identified))
