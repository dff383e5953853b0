"""Shared checks of a CLI run's output (the tables of test_cli_errors and test_hostile).

And the short simulated logs that CLI tests run on.
"""

from __future__ import annotations

from pathlib import Path

#: a 0.3-s simulated log at 100 Hz (``.format(seed=...)``)
SHORT_SCENARIO = """\
scenario:
  name: short
  truth: nonlinear
  duration: 0.3
  rate: 100.0
  seed: {seed}
  pressure: {{type: ramp, start: 2.8, end: 3.2, t0: 0.0, t1: 0.3}}
  noise: {{markers: 1.0e-4}}
"""


def tables_and_logs(d: Path, scenarios: dict[str, str], *, with_tables: bool = False) -> Path:
    """Write ``d/t.npz`` (``softobs precompute``) and ``d/<name>.csv`` for each scenario text.

    With ``with_tables`` the logs are simulated with those tables (``--tables``).
    """
    from click.testing import CliRunner

    from softobs.cli import main

    r = CliRunner().invoke(main, ["precompute", "-o", str(d / "t.npz"), "--quiet"])
    assert r.exit_code == 0, r.output
    for name, text in scenarios.items():
        (d / f"{name}.yaml").write_text(text)
        extra = ["--tables", str(d / "t.npz")] if with_tables else []
        r = CliRunner().invoke(main, ["simulate", str(d / f"{name}.yaml"), *extra, "-o",
                                      str(d / f"{name}.csv"), "--quiet"])
        assert r.exit_code == 0, r.output
    return d


def outcome_message(r, status: int) -> str:
    """Check a CliRunner result's exit status and its one ``Error:`` line; return the text.

    With ``status`` 1 the output must end with exactly one ``Error: ...`` line, which is
    returned; with 2 (usage) click's whole message is returned. Never a traceback.
    """
    assert r.exit_code == status, r.output
    assert "Traceback" not in r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    if status != 1:
        return r.output
    errors = [ln for ln in lines if ln.startswith("Error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], r.output
    return errors[0]
