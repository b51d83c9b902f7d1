"""The one handler of user errors at the entry points: one line on stderr, exit status 2."""

from __future__ import annotations

import pytest

from actgen.errors import USER_ERROR_STATUS, UserError, reports_user_errors


@reports_user_errors("actgen thing")
def command(problem: Exception | None = None, status: int = 0) -> int:
    """A command that fails with `problem`, or returns `status`."""
    if problem is not None:
        raise problem
    return status


def test_a_user_error_is_one_line_naming_the_program_and_exit_status_2(capsys):
    assert command(UserError("no config at runs/x: run `actgen datasets` first")) == USER_ERROR_STATUS == 2
    captured = capsys.readouterr()
    assert captured.err == "actgen thing: error: no config at runs/x: run `actgen datasets` first\n" and captured.out == ""


def test_a_command_that_succeeds_or_fails_otherwise_keeps_its_status(capsys):
    assert command(status=0) == 0
    assert command(status=1) == 1
    assert capsys.readouterr().err == ""


def test_errors_of_other_kinds_are_not_caught_unless_named():
    with pytest.raises(TimeoutError):
        command(TimeoutError("no rollout"))
    lenient = reports_user_errors("fuzz_bus", TimeoutError)(command.__wrapped__)
    assert lenient(TimeoutError("no rollout")) == USER_ERROR_STATUS
