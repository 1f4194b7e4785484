"""The one error a user's mistake raises, for every program of the project.

`UserError` is a bad flag, file or value: the program that catches it (`aftc`,
`aftc-autopilot`) prints it as one line on stderr and exits with status 2, never a
traceback. This module imports nothing of the project, so any module of the three
packages can raise it without importing a command line.
"""


class UserError(Exception):
    """A mistake in what the user asked for; printed as one line, exit status 2."""
