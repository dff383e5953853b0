"""``columns.json``: the unit and one-line meaning of every column and summary key.

Every results folder carries it, so that a table explains itself without the docs.
:func:`describe_columns` documents the columns a file actually has (by exact name or by
prefix rule), :func:`describe_summary` the keys of ``summary.json``. A column or key
that no rule knows is described as ``undocumented`` (the tests refuse that), so a new
column gets its entry here, next to the others.
"""

from __future__ import annotations

__all__ = ["COORDINATE_MEANINGS", "UNDOCUMENTED", "columns_json", "describe_columns",
           "describe_summary"]

#: What is written for a column or key that no rule below knows.
UNDOCUMENTED = "undocumented"

#: The five angles of thread i (from disc i to disc i+1), MODEL.md 1.
COORDINATE_MEANINGS = {
    "alpha": "direction of the tilt of thread {i}: rotation about disc {i}'s normal z "
             "turning its x axis onto the tilt axis",
    "beta": "tilt of thread {i} away from disc {i}'s normal, about the tilt axis",
    "gamma": "twist about thread {i}",
    "psi": "first rotation aligning disc {j} at the end of thread {i} (about x)",
    "phi": "second rotation aligning disc {j} at the end of thread {i} (about y)",
}

_QUANTITIES = {  # column prefix -> (unit, meaning of the coordinate's value)
    "q": ("rad", "estimated angle {c}: {m}"),
    "qd": ("rad/s", "estimated angular velocity of {c}"),
    "p": ("kg m^2/s", "estimated generalized momentum of {c}"),
    "tau": ("N m", "softobs' estimate of the generalized contact torque on {c} "
                   "(0 without contact)"),
    "tau_observer": ("N m", "the observer's own per-sample torque estimate on {c}"),
    "true_q": ("rad", "true angle {c} (simulated logs)"),
    "true_qd": ("rad/s", "true angular velocity of {c} (simulated logs)"),
    "true_p": ("kg m^2/s", "true generalized momentum of {c} (simulated logs)"),
    "true_tau": ("N m", "true generalized contact torque on {c} (simulated logs)"),
}

_CONTACTS = {
    "start": ("s", "start of the detected contact interval"),
    "end": ("s", "end of the detected contact interval"),
    "start_std": ("s", "one standard deviation of start (the structured estimator's onset)"),
    "end_std": ("s", "one standard deviation of end"),
    "kind": ("", "'point' (a point force on a disc explains the torques within their noise) "
                 "or 'not a point contact' (tau_* is then the observer's torque there)"),
    "peak_tau": ("N m", "largest |tau_i| over the interval and the coordinates (at coord)"),
    "coord": ("", "the coordinate where peak_tau is"),
    "disc": ("1", "the disc the force acts on (1-based; disc 1 is the fixed root)"),
    "point": ("", "the identified point on that disc: 'rim <angle in degrees>' "
                  "(measured in the disc plane from the thread's attachment), 'centre', or "
                  "a configured point's name"),
    "rim_deg": ("deg", "the rim angle of the point (empty off the rim)"),
    "point_x": ("m", "the contact point, world x, at the mean pose of the contact"),
    "point_y": ("m", "the contact point, world y, at the mean pose of the contact"),
    "point_z": ("m", "the contact point, world z, at the mean pose of the contact"),
    "fx": ("N", "identified contact force, world x (mean over the interval)"),
    "fy": ("N", "identified contact force, world y (mean over the interval)"),
    "fz": ("N", "identified contact force, world z (mean over the interval)"),
    "fx_std": ("N", "one standard deviation of fx"),
    "fy_std": ("N", "one standard deviation of fy"),
    "fz_std": ("N", "one standard deviation of fz"),
    "chi2": ("1", "the point-force fit's chi-square against the free-motion noise model"),
    "dof": ("1", "the degrees of freedom of chi2"),
    "force": ("N", "magnitude |f| of the identified force"),
    "force_std": ("N", "one standard deviation of |f|, from the torque noise floor and "
                       "the fit (the point's uncertainty included)"),
    "confidence": ("1", "how much better the chosen disc explains the torques than the "
                        "best other disc: 1 - sqrt((chi2 + 1) / (chi2_runner_up + 1)); "
                        "0 = a tie, near 1 = unambiguous. It is not a probability that "
                        "the contact is real"),
}

_SUMMARY = {
    "softobs_version": ("", "version of softobs that wrote the folder"),
    "log": ("", "the input log, as given"),
    "method": ("", "the estimator (smo: the switched sliding-mode observer)"),
    "settings": ("", "the observer settings used (gains, filter, operating points in Pa)"),
    "scheme": ("", "the integration scheme of the estimator"),
    "tables": ("", "where the operating-point tables came from"),
    "samples": ("1", "number of samples (rows of estimates.csv)"),
    "duration_s": ("s", "last sample time minus first"),
    "measured_samples": ("1", "samples where the markers determined q"),
    "unmeasured_samples": ("1", "samples where they did not (too few markers)"),
    "missing_marker_samples": ("1", "per marker: samples where it is missing"),
    "marker_residual_rms_m": ("m", "RMS distance measured - reconstructed marker, whole run"),
    "marker_residual_rms_after_1s_m": ("m", "the same after the start-up skip "
                                             "(startup_skip_s, 1 s)"),
    "subsystem_samples": ("1", "per subsystem (1-based): samples it was active"),
    "contacts": ("1", "number of detected contact intervals (rows of contacts.csv)"),
    "contact_detection": ("", "how contacts were detected (keys below)"),
    "contact_detection.score": ("", "what is compared with the threshold"),
    "contact_detection.threshold": ("noise floors, or N m", "onset threshold of the score"),
    "contact_detection.release": ("noise floors, or N m", "release threshold of the score"),
    "contact_detection.noise_floor": ("N m", "per coordinate: the free-motion noise floor "
                                             "of tau (25th percentile over 0.5 s windows of "
                                             "the RMS of tau_i); a dict coord -> value"),
    "contact_detection.correlation_time_s": ("s", "the structured estimator's noise "
                                                  "correlation time (its whitening)"),
    "contact_detection.blocks": ("1", "50-ms blocks the structured estimator explained"),
    "contact_detection.not_point_blocks": ("1", "blocks no point force explains"),
    "contact_detection.skip": ("s", "no detection in the first skip seconds (the "
                                    "observer's convergence)"),
    "warnings": ("", "warnings about the input and the estimate"),
    "marker_check": ("m", "the marker-residual check: residual after 1 s, noise floor, limit, "
                          "whether it was exceeded (and forced), the likely cause; when "
                          "the estimate but not the markers exceeded it, the samples "
                          "beyond the limit among those with markers (counts)"),
    "registration": ("", "the rigid transform from the base markers to the tracker's frame: "
                         "quaternion (xyzw), axis-angle (deg), translation (m), fit residual, "
                         "whether the base moved"),
    "warning_count": ("1", "number of warnings"),
    "timings": ("s", "wall-clock time of each stage (not deterministic)"),
    "errors_vs_truth": ("", "errors against the log's true_* columns, per quantity (q, "
                            "qd, p, tau, in their units): rmse (whole run), rmse_after_1s "
                            "and max_after_1s (after the start-up skip), rms_truth"),
    "pressure_unit": ("", "the unit of estimates.csv's pressure column (the unit the log "
                          "was read in)"),
    "startup_skip_s": ("s", "start-up skip: the '_after_1s' numbers leave out the first "
                            "startup_skip_s seconds (the observer converging)"),
    "table_format": ("", "how the tables are stored: csv, csv.gz or parquet"),
    "contact_estimator": ("", "what tau_* and contacts.csv report: structured (the offline "
                              "contact estimator) or none (the observer's own torque)"),
    "not_point_contacts": ("1", "rows of contacts.csv whose torques no point force explains"),
}


def _coord_parts(c: str) -> tuple[str, str]:
    base = c.rstrip("0123456789")
    return base, c[len(base):]


def _coord_text(c: str) -> str:
    base, num = _coord_parts(c)
    m = COORDINATE_MEANINGS.get(base)
    if m is None or not num:
        return c
    i = int(num)
    return m.format(i=i, j=i + 1)


def _describe(col: str, *, coords, markers, pressure_unit: str) -> dict:
    if col == "time":
        return {"unit": "s", "meaning": "sample time of the log"}
    if col == "pressure":
        return {"unit": pressure_unit, "meaning": f"chamber gauge pressure, in {pressure_unit} "
                                                  "(the unit the log was read in)"}
    if col == "subsystem":
        return {"unit": "1", "meaning": "the observer's active subsystem (1-based index of "
                                        "the operating point)"}
    if col == "measured":
        return {"unit": "1", "meaning": "1 where the markers determined q, else 0"}
    if col in ("contact_fx", "contact_fy", "contact_fz"):
        return {"unit": "N", "meaning": f"identified contact force, world {col[-1]}, per "
                                        "sample (empty outside the contacts)"}
    for prefix in sorted(_QUANTITIES, key=len, reverse=True):
        if col.startswith(prefix + "_") and col[len(prefix) + 1:] in coords:
            c = col[len(prefix) + 1:]
            unit, meaning = _QUANTITIES[prefix]
            return {"unit": unit, "meaning": meaning.format(c=c, m=_coord_text(c))}
    for m in markers:
        for ax in "xyz":
            if col == f"{m}_{ax}":
                return {"unit": "m", "meaning": f"marker {m}, measured {ax} in the root-disc "
                                                "frame (empty where missing)"}
            if col == f"{m}_{ax}_est":
                return {"unit": "m", "meaning": f"marker {m}, {ax} reconstructed from the "
                                                "estimate (forward kinematics)"}
        if col == f"{m}_err":
            return {"unit": "m", "meaning": f"distance between measured and reconstructed "
                                            f"marker {m}"}
    if col in _CONTACTS:
        unit, meaning = _CONTACTS[col]
        return {"unit": unit, "meaning": meaning}
    return {"unit": None, "meaning": UNDOCUMENTED}


def describe_columns(columns, *, coords, markers=(), pressure_unit: str = "psi") -> dict:
    """Describe each column name: its unit and meaning.

    Parameters
    ----------
    columns : sequence of str
        The column names of one table.
    coords, markers : sequence of str
        The coordinate names (n,) and marker names (m,).
    pressure_unit : str
        The unit of the ``pressure`` column.

    Returns
    -------
    dict
        ``{column: {"unit": str or None, "meaning": str}}`` in the columns' order.
    """
    coords, markers = tuple(coords), tuple(markers)
    return {c: _describe(c, coords=coords, markers=markers, pressure_unit=pressure_unit)
            for c in columns}


def describe_summary(summary: dict) -> dict:
    """Describe every key of ``summary.json`` (and of ``contact_detection``): unit, meaning.

    Parameters
    ----------
    summary : dict
        The summary as written.

    Returns
    -------
    dict
        ``{key: {"unit": ..., "meaning": ...}}``; nested keys are dotted
        (``contact_detection.noise_floor``).
    """
    keys = list(summary)
    keys += [f"contact_detection.{k}" for k in summary.get("contact_detection") or {}]
    out = {}
    for k in keys:
        unit, meaning = _SUMMARY.get(k, (None, UNDOCUMENTED))
        out[k] = {"unit": unit, "meaning": meaning}
    return out


def columns_json(tables: dict, summary: dict, *, coords, markers, pressure_unit: str) -> dict:
    """Build the content of ``columns.json``.

    Parameters
    ----------
    tables : dict
        File name -> its column names (``{"estimates.csv": [...], ...}``).
    summary : dict
        The content of ``summary.json``.
    coords, markers : sequence of str
        Coordinate names (n,) and marker names (m,).
    pressure_unit : str
        The unit of the ``pressure`` column.

    Returns
    -------
    dict
        ``{file: {column: {"unit", "meaning"}}, "summary.json": {...}, "coordinates": {...}}``
    """
    out = {name: describe_columns(cols, coords=coords, markers=markers,
                                  pressure_unit=pressure_unit)
           for name, cols in tables.items()}
    out["summary.json"] = describe_summary(summary)
    out["coordinates"] = {c: _coord_text(c) for c in coords}
    return out
