"""``softobs calibrate``: read the logs, find the holds, fit, and write the robot config.

:func:`calibrate` computes everything and writes nothing (every bad input is an error
before any output exists); :func:`write_calibration` then writes ``calibrated.yaml`` and
``calibration.json`` atomically.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from softobs.atomic import atomic_write_text, sha256_file
from softobs.calibrate.config import CalibrationConfig
from softobs.calibrate.damping import fit_damping
from softobs.calibrate.fit import FitResult, fit, single_thread_blas
from softobs.calibrate.holds import find_holds, load_points
from softobs.calibrate.identifiability import identifiability, suggest_log
from softobs.calibrate.parameters import LOG_GROUPS, ParameterSpace, robot_yaml
from softobs.config.parse import RobotConfig
from softobs.errors import DataError, SoftobsError
from softobs.io.readers import read_any
from softobs.io.registration import register_log
from softobs.io.text import check_file

__all__ = ["Calibration", "calibrate", "write_calibration"]

MIN_HOLDS = 3             # fewer static holds than this: too little data
MAX_MARKER_RMS = 1e-3     # m: a fitted marker residual above this is another robot


@dataclass(frozen=True, eq=False)
class Calibration:
    """A finished calibration (nothing written yet).

    Attributes
    ----------
    cal : CalibrationConfig
    nominal : RobotConfig
    space : ParameterSpace
    holds : list of Hold
    result : FitResult
    ident : dict
        From :func:`softobs.calibrate.identifiability.identifiability`.
    suggestion : dict or None
        From :func:`softobs.calibrate.identifiability.suggest_log`.
    config : RobotConfig
        The calibrated robot.
    yaml_text : str
        ``calibrated.yaml``'s text.
    report : dict
        ``calibration.json``'s content.
    logs : list of Log
    warnings : list of str
    seconds : float
    """

    cal: CalibrationConfig
    nominal: RobotConfig
    space: ParameterSpace
    holds: list
    result: FitResult
    ident: dict
    suggestion: dict | None
    config: RobotConfig
    yaml_text: str
    report: dict
    logs: list
    warnings: list
    seconds: float


def _read(cal: CalibrationConfig, rcfg: RobotConfig, model):
    """Read every log of ``cal``, registered to the root-disc frame by its base markers."""
    logs = []
    for spec in cal.logs:
        for j, load in enumerate(spec.loads):
            if load.disc > rcfg.n_discs:
                raise DataError(f"{spec.where}.loads[{j}].disc: the robot ({rcfg.source}) has "
                                f"discs 1..{rcfg.n_discs}, got {load.disc}")
        try:
            check_file(spec.path)
        except DataError as exc:
            raise DataError(f"{spec.where}.log: {exc} (relative paths are taken from the "
                            "calibration file's folder)") from None
        try:
            log = read_any(spec.path, rcfg.marker_names, fmt=spec.fmt,
                           pressure_path=spec.pressure_path, pressure_unit=spec.pressure_unit,
                           marker_unit=spec.marker_unit)
            log, _ = register_log(log, model.marker_disc, model.marker_local,
                                  spec.marker_unit or "m")
        except SoftobsError as exc:
            raise DataError(f"{spec.where}: {exc} (is it a log of the robot "
                            f"{rcfg.name} in {rcfg.source}?)") from None
        logs.append(log)
    return logs


def _outlier_warnings(cal, holds, result) -> list[str]:
    out = []
    for i, spec in enumerate(cal.logs):
        idx = [h for h, hold in enumerate(holds) if hold.log == i]
        bad = [h for h in idx if result.weights[h] == 0.0]
        if not bad:
            continue
        med = float(np.median(result.chi2_after[result.weights > 0]))
        spans = ", ".join(f"{holds[h].t0:.1f}-{holds[h].t1:.1f} s" for h in bad[:5])
        what = ("an unexpected contact in a free log?" if not spec.loads else
                "an unexpected contact, or loads that differ from the file?")
        worst = max(result.chi2_after[h] for h in bad) / max(med, 1e-300)
        out.append(f"{spec.path}: {len(bad)} of {len(idx)} static holds ({spans}) do not fit "
                   f"the others (residual up to {worst:.3g} times the median): {what} "
                   f"They are left out of the fit.")
    return out


def calibrate(cal: CalibrationConfig, rcfg: RobotConfig, ocfg=None, *, say=None,
              suggest: bool = True) -> Calibration:
    """Fit the robot's parameters to the calibration logs.

    Parameters
    ----------
    cal : CalibrationConfig
        The calibration file.
    rcfg : RobotConfig
        The nominal robot (the prior's centre).
    ocfg : ObserverConfig, optional
        The estimator used for the damping fit (default: the shipped observer config).
    say : callable, optional
        Progress messages.
    suggest : bool, optional
        Search the extra log that would pin down the parameters left at their prior.

    Returns
    -------
    Calibration

    Raises
    ------
    DataError
        For a missing log, a load on a disc that does not exist, a log of another robot
        (its markers are not the robot's, or the fitted marker residual is far above the
        noise) or too little data.
    """
    tell = say or (lambda _m: None)
    tic = time.perf_counter()
    space = ParameterSpace(rcfg, cal.parameters, cal.prior)
    logs = _read(cal, rcfg, space.model)
    holds, warnings = [], []
    for i, (spec, log) in enumerate(zip(cal.logs, logs, strict=True)):
        found = find_holds(log, space.model, spec.loads, i)
        tell(f"{spec.path}: {log.n_samples} samples, {len(found)} static holds")
        if not found:
            warnings.append(f"{spec.path}: no static hold found (the pressure must stay "
                            f"constant for at least 1 s); the log is not used")
        holds += found
    warnings += [w for log in logs for w in log.warnings]
    if len(holds) < MIN_HOLDS:
        raise DataError(f"{cal.source}: too little data: {len(holds)} static hold(s) in "
                        f"{len(logs)} log(s), at least {MIN_HOLDS} are needed (hold the "
                        f"pressure still for 1-2 s at several pressures, with and without "
                        f"known loads)")
    with single_thread_blas():
        result = fit(space, holds, say=tell)
    used = result.weights > 0
    rms = float(np.sqrt(np.mean(result.marker_rms_after[used] ** 2)))
    if used.sum() < max(MIN_HOLDS, 0.5 * len(holds)) or rms > MAX_MARKER_RMS:
        raise DataError(f"{cal.source}: the logs do not fit the robot {rcfg.name} "
                        f"({rcfg.source}): marker residual {rms * 1e3:.3g} mm after the fit, "
                        f"{int((~used).sum())} of {len(holds)} holds rejected; are they logs "
                        f"of another robot?")
    warnings += _outlier_warnings(cal, holds, result)
    damping = {}
    fitted = set(result.fit_idx.tolist())
    if "damping" in cal.parameters:
        if ocfg is None:
            from softobs.config.parse import load_observer_config
            from softobs.resources import shipped

            ocfg = load_observer_config(shipped("configs", "observer.yaml"))
        clean = [i for i in range(len(logs))
                 if not any(result.weights[h] == 0 for h, hold in enumerate(holds)
                            if hold.log == i)]
        with single_thread_blas():
            theta, sd_d, idx_d, damping = fit_damping(
                space, result.theta, [logs[i] for i in clean],
                [load_points(space.model, cal.logs[i].loads) for i in clean], ocfg, say=tell)
        sd = result.sd.copy()
        sd[idx_d] = sd_d
        result = dataclasses.replace(result, theta=theta, sd=sd)
        fitted |= set(idx_d.tolist())
        tell(f"damping: filtered equation error {damping.get('rms_before', 0) * 1e3:.3g} -> "
             f"{damping.get('rms_after', 0) * 1e3:.3g} mN m")
    ident = identifiability(space, result, fitted=sorted(fitted))
    suggestion = None
    if suggest:
        with single_thread_blas():
            suggestion = suggest_log(space, result, [h for h, u in zip(holds, used,
                                                                       strict=True) if u])
    name = f"{rcfg.name}-calibrated"
    config = space.config(result.theta, name=name)
    seconds = time.perf_counter() - tic
    report = _report(cal, rcfg, space, holds, result, ident, suggestion, logs, warnings,
                     seconds, fitted)
    report["damping_fit"] = damping
    text = robot_yaml(config, _header(cal, rcfg, report))
    return Calibration(cal, rcfg, space, holds, result, ident, suggestion, config, text,
                       report, logs, warnings, seconds)


def _report(cal, rcfg, space, holds, result, ident, suggestion, logs, warnings, seconds,
            fitted):
    nominal = space.nominal_values()
    values = space.values(result.theta)
    sd = space.value_sd(result.theta, result.sd)
    params = []
    for i, nm in enumerate(space.names):
        params.append({"name": nm, "group": space.group[i], "nominal": float(nominal[i]),
                       "estimate": float(values[i]), "sd": float(sd[i]),
                       "prior_sd": float(space.sd[i]),
                       "relative": space.group[i] in LOG_GROUPS,
                       "sd_ratio": float(ident["ratio"][i]),
                       "fitted": bool(i in fitted)})
    per_log = []
    for i, spec in enumerate(cal.logs):
        idx = [h for h, hold in enumerate(holds) if hold.log == i]
        per_log.append({
            "log": spec.path, "sha256": sha256_file(spec.path),
            "samples": logs[i].n_samples, "loads": len(spec.loads), "holds": len(idx),
            "rejected_holds": int(sum(result.weights[h] == 0 for h in idx)),
            "marker_rms_before_m": _rms(result.marker_rms_before[idx]),
            "marker_rms_after_m": _rms(result.marker_rms_after[idx]),
            "holds_detail": [{"t0": holds[h].t0, "t1": holds[h].t1,
                              "pressure_psi": holds[h].pressure / 6894.757293168361,
                              "marker_rms_before_m": float(result.marker_rms_before[h]),
                              "marker_rms_after_m": float(result.marker_rms_after[h]),
                              "chi2_before": float(result.chi2_before[h]),
                              "chi2_after": float(result.chi2_after[h]),
                              "used": bool(result.weights[h] > 0)} for h in idx]})
    return {
        "calibration": cal.source, "nominal_robot": rcfg.source,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "logs": per_log, "parameters": params,
        "fit": {"method": "MAP, joint output error over static holds "
                          "(markers + static equilibrium + prior), least_squares trf, "
                          "complex-step Jacobian",
                "holds": len(holds), "holds_used": int((result.weights > 0).sum()),
                "unknowns": int(result.fit_idx.size + result.Q.size),
                "cost": result.cost, "evaluations": result.nfev, "seconds": seconds},
        "identifiability": {"at_prior": ident["at_prior"], "determined": ident["determined"],
                            "n_determined": ident["n_determined"],
                            "singular_values": [float(x) for x in ident["singular_values"]],
                            "suggestion": suggestion},
        "not_fitted": [space.names[i] for i in range(space.size) if i not in fitted],
        "warnings": list(warnings),
    }


def _rms(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")


def _header(cal, rcfg, report) -> str:
    f = report["fit"]
    lines = [f"Calibrated by softobs calibrate from {cal.source} on {report['date']},",
             f"starting from {rcfg.source} ({rcfg.name}).", "Logs (sha256):"]
    for lg in report["logs"]:
        lines.append(f"  {os.path.basename(lg['log'])} {lg['sha256']}  ({lg['holds']} holds, "
                     f"marker rms {lg['marker_rms_before_m'] * 1e3:.3g} -> "
                     f"{lg['marker_rms_after_m'] * 1e3:.3g} mm)")
    lines += [f"Fit: {f['method']};", f"  {f['holds_used']} of {f['holds']} holds, "
              f"{f['unknowns']} unknowns, {f['evaluations']} evaluations, "
              f"{f['seconds']:.1f} s.",
              f"Parameters left at their prior: {len(report['identifiability']['at_prior'])}"
              f" (see calibration.json); not fitted (nominal): "
              f"{', '.join(report['not_fitted']) or 'none'}."]
    return "\n".join(lines)


def write_calibration(calib: Calibration, output, report_dir=None) -> list[str]:
    """Write ``calibrated.yaml`` (``output``) and ``calibration.json`` beside it, atomically.

    Parameters
    ----------
    calib : Calibration
    output : path-like
        The robot config to write.
    report_dir : path-like, optional
        Also copy ``calibration.json`` there.

    Returns
    -------
    list of str
        The files written.
    """
    output = Path(output)
    if output.parent and not output.parent.exists():
        output.parent.mkdir(parents=True, exist_ok=True)
    js = json.dumps(calib.report, indent=2, sort_keys=True, default=float) + "\n"
    json_path = output.parent / "calibration.json"
    atomic_write_text(json_path, js)
    atomic_write_text(output, calib.yaml_text)
    return [str(output), str(json_path)]
