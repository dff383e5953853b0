"""Shared checks of a CLI run's output (the tables of test_cli_errors and test_hostile)."""

from __future__ import annotations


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
