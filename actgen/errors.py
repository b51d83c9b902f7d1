"""Errors a user can cause: the CLI prints them as one line and exits non-zero."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import ParamSpec

USER_ERROR_STATUS = 2
"""The exit status of a command or service stopped by a user error: running it again as it is would not help."""

P = ParamSpec("P")


class UserError(Exception):
    """A problem with the user's input (a flag, a file, a directory), not a bug in actgen."""


def reports_user_errors(program: str, *also: type[Exception]) -> Callable[[Callable[P, int]], Callable[P, int]]:
    """Wraps a command's entry point (it returns an exit status): a UserError it raises, or one
    of the `also` types, is printed on stderr as one line, `<program>: error: <message>`, and the
    command returns USER_ERROR_STATUS."""
    caught = (UserError, *also)

    def wrap(main: Callable[P, int]) -> Callable[P, int]:
        @functools.wraps(main)
        def guarded(*args: P.args, **kwargs: P.kwargs) -> int:
            try:
                return main(*args, **kwargs)
            except caught as error:
                print(f"{program}: error: {error}", file=sys.stderr)
                return USER_ERROR_STATUS

        return guarded

    return wrap
