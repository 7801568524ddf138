"""The one base of every error a user can act on.

Library code raises its own subclasses (``GainFileError``, ``AirframeError``,
``TrajectoryError``, ``LinkError``, ...), each with a one-line message that
names the file, flag, field or vehicle and what to do; the command line
prints such an error as that one line with exit status 2.  Anything else
escaping a command is a bug in quadpilot.
"""


class UserError(Exception):
    """A problem the user can fix; its message is one line."""
