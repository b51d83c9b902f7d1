"""Errors a user can cause: the CLI prints them as one line and exits non-zero."""


class UserError(Exception):
    """A problem with the user's input (a flag, a file, a directory), not a bug in actgen."""
